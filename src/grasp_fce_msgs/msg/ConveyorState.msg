# State of the sorting-line cycle (article section 3: stop, evaluate, sort, resume).
uint8 MOVING = 0
uint8 STOPPED_AT_EVALUATION = 1
uint8 SORTING = 2
uint8 RESUMING = 3

std_msgs/Header header
uint8 state
uint32 batch_id
uint32 clusters_remaining
string detail
