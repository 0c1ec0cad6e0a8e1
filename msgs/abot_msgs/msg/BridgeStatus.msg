# Motor bridge health, published at 10 Hz.
uint8 WATCHDOG_OK=0       # fresh arbiter command and robot state
uint8 WATCHDOG_HOLD=1     # arbiter command stale: holding the last targets
uint8 WATCHDOG_DAMPING=2  # arbiter command lost, estop or rejected command: damping
uint8 WATCHDOG_PASSIVE=3  # robot state lost: motors passive
std_msgs/Header header
uint8 watchdog
string watchdog_reason
bool estop_latched
uint64 ticks
uint64 overruns           # ticks that started after their deadline had passed
float64 period_mean_ms
float64 jitter_p50_us     # |actual - nominal| period, over the last status window
float64 jitter_p99_us
float64 jitter_max_us
uint64 commands_received
uint64 commands_rejected
uint64 position_clamps
uint64 torque_clamps
uint64 velocity_guard_trips
uint64 rate_clamps        # joint-ticks whose target was slowed to the joint's velocity limit (target_rate_factor)
uint64 lowstate_misses
float64 estop_latency_ms   # newest e-stop: from its sending (writer's source timestamp) to the first damping command sent; NaN before any
InputStats[] inputs        # every subscription of the node: received, rejected, writers, QoS mismatches
