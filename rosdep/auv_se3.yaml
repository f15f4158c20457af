# rosdep keys of auv-se3 that rosdistro does not define (its rosdep/python.yaml has no rosbags, mcap, dask,
# distributed, pyarrow or casadi; numba: the planner's compiled kernels need the pinned PyPI release, not the
# distribution's):
# pure-Python packages from PyPI, named after rosdistro's convention for pip sources (python3-<name>-pip).
# Register once, then `rosdep install --from-paths src --ignore-src`:
#   echo "yaml file://$PWD/rosdep/auv_se3.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-auv-se3.list
#   rosdep update
# The versions are pinned in requirements.lock.
python3-rosbags-pip:
  debian:
    pip:
      packages: [rosbags]
  ubuntu:
    pip:
      packages: [rosbags]
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-numba-pip:
  debian:
    pip:
      packages: [numba]
  ubuntu:
    pip:
      packages: [numba]
python3-distributed-pip:
  debian:
    pip:
      packages: [distributed]
  ubuntu:
    pip:
      packages: [distributed]
python3-pyarrow-pip:
  debian:
    pip:
      packages: [pyarrow]
  ubuntu:
    pip:
      packages: [pyarrow]
python3-casadi-pip:
  debian:
    pip:
      packages: [casadi]
  ubuntu:
    pip:
      packages: [casadi]
