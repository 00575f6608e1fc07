"""The ROS 2 layer every node of the stack shares (the ROS-free core is hzd_core)."""
