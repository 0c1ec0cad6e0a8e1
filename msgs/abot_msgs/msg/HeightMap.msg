# A 2.5-D height map around the robot from the LiDAR memory (report §3.2.3), laid out as grid_map's
# GridMap: a rectangle of size_x x size_y cells of `resolution` m, centred on `pose` and turned by
# its yaw, one float32 array per layer. It is level (z up) and turns with the robot's heading.
#
# Cell (i, j) is at index i + j * size_x, its centre at ((i + 0.5) * resolution - length_x / 2,
# (j + 0.5) * resolution - length_y / 2) in the map's own frame (x along the robot's heading, y to
# its left), length_x = size_x * resolution. (grid_map's GridMap stores the same cells column-major
# from the +x, +y corner: flip both axes to convert.)
std_msgs/Header header    # stamp: capture time of the newest scan in the memory; frame_id: the odometry frame
geometry_msgs/Pose pose   # the map's centre and heading (yaw only) in header.frame_id
float32 resolution        # m per cell
uint32 size_x             # cells along the map's x
uint32 size_y             # cells along its y
float32[] elevation       # m, z in header.frame_id of the highest surface in the cell; NaN where never seen
float32[] confidence      # [0, 1]: the share of the memory's frames that saw the cell
float32[] age             # s from the newest frame that saw the cell to the stamp; NaN where never seen
uint32 frames             # frames in the memory when it was made
bool ego_motion           # older frames re-expressed by odometry (false: the ablation of Table 12)
