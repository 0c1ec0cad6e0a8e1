# The LiDAR memory encoder's latent (report §3.2.3: per-frame CNN features and scan age into one
# latent for the perceptive policy), from the ONNX model the lidar_memory node was given.
std_msgs/Header header    # stamp: capture time of the newest scan; frame_id: the odometry frame
string model              # the encoder's file name
float32[] latent
