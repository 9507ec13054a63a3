"""
Online data-driven LPV identification of a turboshaft engine (MLOS-ELM), with ROS 2 nodes.

The public API is re-exported here, so that user code does not depend on file locations::

    from lpv_ident import IdentifierConfig, MLOSELM, predict, decode_model

Folders by role (docs/architecture.md): ``identification/`` the rclpy-free MLOS-ELM core,
``engine/`` the T700 plant and its simulator, ``ros/`` the nodes and the message interface
around them, ``evaluation/`` and ``mpc/`` the studies, ``utils/`` small shared helpers.
Names are imported on first use (PEP 562), so ``import lpv_ident.engine`` does not load the
compiled identifier kernels.
"""

import importlib

__version__ = '0.1.0'

#: Public name -> module that defines it.
_EXPORTS = {
    'MLOSELM': 'lpv_ident.identification.mlos_elm',
    'StepResult': 'lpv_ident.identification.mlos_elm',
    'IdentifierConfig': 'lpv_ident.identification.config',
    'LPVModel': 'lpv_ident.identification.lpv_model',
    'PhysicalLPVModel': 'lpv_ident.identification.lpv_model',
    'Normalizer': 'lpv_ident.identification.normalization',
    'Forecast': 'lpv_ident.identification.prediction',
    'predict': 'lpv_ident.identification.prediction',
    'StateObserver': 'lpv_ident.identification.state_observer',
    'decode_model': 'lpv_ident.ros.model_codec',
    'encode_model': 'lpv_ident.ros.model_codec',
    'EngineSimulator': 'lpv_ident.engine.simulator',
    'SimulatorConfig': 'lpv_ident.engine.simulator',
    'InputError': 'lpv_ident.utils.validation',
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    """Import a public name from its module on first use (PEP 562)."""
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}') from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    """List the public API beside the module's own names."""
    return sorted(set(globals()) | set(__all__))
