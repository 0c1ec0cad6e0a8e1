geometry_msgs/Point root_position      # m, world frame of the clip
geometry_msgs/Quaternion root_orientation
float64[] joint_positions              # rad, in the reference's joint_names order
