<?xml version="1.0" encoding="UTF-8"?>
<!-- SROS2 access control policy of the lpv_ident suite (docs/security.md): one enclave per
     node process, each profile naming exactly the topics the node publishes and subscribes
     (relative names resolve in the profile's namespace ns; set ns="/engine1" for a suite
     started with __ns:=/engine1) and the parameter services every rclpy node offers.
     Use: ros2 security generate_artifacts -k KEYSTORE -p lpv_ident.policy.xml -->
<policy version="0.2.0">
  <enclaves>
    <enclave path="/lpv_ident/engine_simulator">
      <profiles>
        <profile ns="/" node="engine_simulator">
          <topics publish="ALLOW">
            <topic>sample</topic>
            <topic>signals/ng_pct</topic>
            <topic>signals/np_pct</topic>
            <topic>signals/p3_kpa</topic>
            <topic>signals/t44_k</topic>
            <topic>signals/wf_kgps</topic>
            <topic>/clock</topic>
            <topic>diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>fuel_command</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/lpv_ident/identifier">
      <profiles>
        <profile ns="/" node="identifier">
          <topics publish="ALLOW">
            <topic>model</topic>
            <topic>prior_error</topic>
            <topic>diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>sample</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/lpv_ident/predictor">
      <profiles>
        <profile ns="/" node="predictor">
          <topics publish="ALLOW">
            <topic>forecast</topic>
            <topic>forecast_error</topic>
            <topic>diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>sample</topic>
            <topic>model</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/lpv_ident/recorder">
      <profiles>
        <profile ns="/" node="recorder">
          <topics publish="ALLOW">
            <topic>diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>sample</topic>
            <topic>model</topic>
            <topic>forecast</topic>
            <topic>forecast_error</topic>
            <topic>prior_error</topic>
            <topic>diagnostics</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/lpv_ident/mpc_controller">
      <profiles>
        <profile ns="/" node="mpc_controller">
          <topics publish="ALLOW">
            <topic>fuel_command</topic>
            <topic>diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>sample</topic>
            <topic>model</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/lpv_ident/suite_monitor">
      <profiles>
        <profile ns="/" node="suite_monitor">
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>forecast_error</topic>
            <topic>prior_error</topic>
            <topic>diagnostics</topic>
            <topic>signals/np_pct</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- run_pipeline in single-process mode: every node and the monitor in one process -->
    <enclave path="/lpv_ident/run_pipeline">
      <profiles>
        <profile ns="/" node="engine_simulator">
          <topics publish="ALLOW">
            <topic>sample</topic>
            <topic>signals/ng_pct</topic>
            <topic>signals/np_pct</topic>
            <topic>signals/p3_kpa</topic>
            <topic>signals/t44_k</topic>
            <topic>signals/wf_kgps</topic>
            <topic>/clock</topic>
            <topic>diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>fuel_command</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
        <profile ns="/" node="identifier">
          <topics publish="ALLOW">
            <topic>model</topic>
            <topic>prior_error</topic>
            <topic>diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>sample</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
        <profile ns="/" node="predictor">
          <topics publish="ALLOW">
            <topic>forecast</topic>
            <topic>forecast_error</topic>
            <topic>diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>sample</topic>
            <topic>model</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
        <profile ns="/" node="recorder">
          <topics publish="ALLOW">
            <topic>diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>sample</topic>
            <topic>model</topic>
            <topic>forecast</topic>
            <topic>forecast_error</topic>
            <topic>prior_error</topic>
            <topic>diagnostics</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
        <profile ns="/" node="mpc_controller">
          <topics publish="ALLOW">
            <topic>fuel_command</topic>
            <topic>diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>sample</topic>
            <topic>model</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
        <profile ns="/" node="suite_monitor">
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>forecast_error</topic>
            <topic>prior_error</topic>
            <topic>diagnostics</topic>
            <topic>signals/np_pct</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
