"""The arm, pure: profiles (limits, poses, gripper), kinematics (Pinocchio), scenes, grasp
candidates, inverse kinematics, time profiles and the pick-and-place planner. numpy + Pinocchio only."""
