# The rosdep keys of auv-se3 that rosdistro does not define: mcap, numba, distributed, pyarrow and casadi from
# PyPI, named after rosdistro's convention for pip sources (python3-<name>-pip).  rosdistro's rosdep/python.yaml
# has no mcap, dask, distributed, pyarrow or casadi key; it has python3-numba (the distribution's package), but
# the planner's compiled kernels are tested with the PyPI release of requirements.lock; python3-rosbags-pip is
# rosdistro's own (since June 2023, ros/rosdistro#37795), so it is not redefined here.
# rosdep installs every -pip key unpinned (the newest release on PyPI, whatever requirements.lock says):
# for the tested versions, `pip install -r requirements.lock` instead (or after).
# Register once, then `rosdep install --from-paths src --ignore-src`:
#   echo "yaml file://$PWD/rosdep/auv_se3.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-auv-se3.list
#   rosdep update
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
