//! ROS `camera_calibration` YAML (`ost.yaml`) reader (placeholder until it lands).
