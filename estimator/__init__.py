"""Sensor-free impact estimation (ANN + UKF). Never imports the simulator (pybullet,
quadenv), so it runs on a real robot's logs."""
