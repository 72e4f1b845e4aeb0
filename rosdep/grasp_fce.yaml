# rosdep rules for the PyPI-only dependencies of grasp-fce that rosdistro may not list.
# Use: echo "yaml file://$PWD/rosdep/grasp_fce.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/10-grasp-fce.list
#      rosdep update && rosdep install --from-paths src --ignore-src -y
# Versions that were tested are pinned in requirements.txt.
python3-rosbags-pip:
  debian: {pip: {packages: [rosbags]}}
  ubuntu: {pip: {packages: [rosbags]}}
python3-mcap-pip:
  debian: {pip: {packages: [mcap]}}
  ubuntu: {pip: {packages: [mcap]}}
python3-ruckig-pip:
  debian: {pip: {packages: [ruckig]}}
  ubuntu: {pip: {packages: [ruckig]}}
python3-ahpy-pip:
  debian: {pip: {packages: [AHPy]}}
  ubuntu: {pip: {packages: [AHPy]}}
