"""From hand to arm: the mapping interface, Seed-B's joint mapping, the pinch, the Cartesian
retargeting (``retarget/``, the QP), the camera → workspace fit and calibration profiles."""
