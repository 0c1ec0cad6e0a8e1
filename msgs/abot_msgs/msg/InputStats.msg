# How one subscription of a node is doing, for the user who wonders why a publisher seems ignored.
# Every node lists its subscriptions in its status message (`inputs`).
string topic
uint64 received              # well-formed samples taken
uint64 rejected              # refused: malformed on the wire, or invalid for the node (NaN, unknown, ...)
uint32 writers               # distinct writers matched since start, any QoS
uint32 incompatible_writers  # writers none of this subscription's readers can match (QoS), each logged once
string last_rejection        # why the newest refusal happened, naming the writer where known
