"""ROS 1 backend: RosDevice (a real arm's driver over ROS) and the ROS face of the simulated arm.

rospy runs in an agent process under the system's ROS Python (see agent.py); nothing here
imports rospy, so the application starts and works without ROS installed.
"""
