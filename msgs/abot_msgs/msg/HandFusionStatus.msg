# The hand-detection fusion's counters and track, published at 10 Hz: what it took, what it refused
# and why, and how it placed the hand.
std_msgs/Header header
uint64 detections          # HandLandmarks taken (any camera)
uint64 rejected            # refused: NaN, unknown camera, wrong size, low score, too few landmarks, behind, too far, no depth
uint64 outliers            # measurements outside the filter's gate (e.g. a false detection on one camera)
uint64 triangulated        # measurements from two or more cameras at one image time
uint64 from_lidar          # single-camera measurements, depth from the LiDAR scan along the ray
uint64 from_hand_size      # single-camera measurements, depth from the hand's apparent size (larger variance)
string last_rejection
bool tracking              # /hand/target is valid
float64 position_sigma_m   # the track's position uncertainty (RMS over the axes), m
InputStats[] inputs        # every subscription of the node: received, rejected, writers, QoS mismatches
