"""ROS 2 message mapping (CDR via rosbags) for MCAP files."""
