"""Small helpers every part uses: input validation, ROS params files, configuration lookup."""
