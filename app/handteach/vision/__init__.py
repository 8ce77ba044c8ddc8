"""Camera geometry from images: ChArUco boards, intrinsic and extrinsic calibration, markers.

Pure functions and small classes over numpy arrays and OpenCV; no threads, no Qt, no devices.
Frames come in as BGR or grey arrays from whoever owns the camera (the GUI's capture worker,
the ``calibrate-camera`` command, the simulator's renderer in the tests), so a real camera and
the simulated one go through the same code.
"""
