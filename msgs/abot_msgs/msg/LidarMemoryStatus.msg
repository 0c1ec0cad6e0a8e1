# The LiDAR memory's counters, published at 10 Hz: what it took, what it refused and why, and what
# it costs.
std_msgs/Header header
string scan_source          # where scans come from (the iceoryx2 service name)
bool source_connected       # that service exists and has a publisher
uint64 scans                # scans taken into the memory
uint64 rejected             # scans refused: non-finite points, empty, oversized, wrong frame, no odometry, stale, out of order
string last_rejection
uint32 frames               # frames in the memory
uint32 points_last          # points of the newest scan
uint32 voxels_last          # its occupied voxels
float64 update_ms_last      # voxelize + memory update + height map of the newest scan, ms
float64 encoder_ms_last     # the encoder's run on it, ms (0 without an encoder)
float64 scan_age_s          # from the newest scan's capture to now; -1 before the first
InputStats[] inputs         # every subscription of the node
