# rosdep keys of lpv_ident's dependencies that rosdistro does not define (see package.xml).
# Register once:  echo "yaml file://$PWD/rosdep/lpv_ident.yaml" | \
#   sudo tee /etc/ros/rosdep/sources.list.d/50-lpv-ident.list && rosdep update
python3-osqp-pip:
  debian:
    pip:
      packages: [osqp]
  ubuntu:
    pip:
      packages: [osqp]
