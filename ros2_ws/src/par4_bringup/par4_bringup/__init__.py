"""Par4 bring-up: the par4 command, the demo launcher and the ROS launch file."""
