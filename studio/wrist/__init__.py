"""Human wrist paths: the file format, from a marker video, the video camera, its calibration."""
