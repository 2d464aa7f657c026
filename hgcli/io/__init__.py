"""Writers and readers for outside formats (rerun, MCAP, rosbag), and atomic file output."""
