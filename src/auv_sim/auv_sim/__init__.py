"""REMUS 100 6-DOF simulator with the paper's disturbances, ROS-free core and sim_node."""
