# The arbiter's state, published at 10 Hz and on every change.
std_msgs/Header header
string state            # current state of the state graph
string previous_state
string active_runner    # whose targets reach /arbiter/command
float64 time_in_state   # s
bool estop_latched
string last_command     # skill of the newest /behavior/command
uint32 commands_received  # commands applied so far: a sender sees its answer when this grows
bool last_command_accepted
string reason           # why the newest command was rejected, or why the state last changed
float64 blend_s         # how long the arbiter blends into this state's own output (graph `blend_s`), s: a runner acts on commands once it is over
InputStats[] inputs        # every subscription of the node: received, rejected, writers, QoS mismatches
