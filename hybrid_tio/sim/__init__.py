"""Simulator of thermal, RGB, body-IMU, foot-IMU and wheel sequences."""
