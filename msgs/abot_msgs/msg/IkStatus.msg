# The IK reference generator's last answer and its counters, published after each request and at
# 10 Hz: what was asked, where the active foot will be, how well, and what was refused.
std_msgs/Header header
uint64 requests
uint64 generated                # references published on /behavior/reference
uint64 rejected                 # requests refused (invalid, unknown frame, behind the robot, out of reach)
string last_rejection
string reference                # the last reference's name
string leg                      # its active front leg: FL | FR
geometry_msgs/Point target      # requested, base frame of the standing robot, m
geometry_msgs/Point reached     # where the reference puts the active foot, same frame, m
float64 residual_m              # |reached - target|: 0 within the solver's tolerance, more when moved into reach
float64 com_margin_m            # CoM inside the support triangle at the hold, m
float64 solve_time_ms           # whole-body solve plus the trajectory
float64 hold_start_s            # the hold (the foot at the target) in the reference's time
float64 hold_end_s
InputStats[] inputs             # every subscription of the node: received, rejected, writers, QoS mismatches
