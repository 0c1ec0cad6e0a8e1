# 21 2-D hand landmarks (MediaPipe order) detected in one camera image.
std_msgs/Header header       # frame_id = camera frame, stamp = image time
string camera                # front, left or right
uint32 image_width
uint32 image_height
float64 score                # detection confidence 0..1
string handedness            # left or right
float64[21] u                # pixel column
float64[21] v                # pixel row
float64[21] visibility       # 0..1
