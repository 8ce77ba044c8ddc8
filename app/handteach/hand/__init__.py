"""The operator's hand, pure: landmarks by name and the observation, filters, features, wrist pose,
gestures and held gestures."""
