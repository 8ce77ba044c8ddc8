"""Demonstrations as robot-learning data sets (LeRobot v3.0)."""
