"""ROS 2 nodes of the graph: the StageNode template and one thin node per stage."""
