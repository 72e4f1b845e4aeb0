# Ground truth of one simulated conveyor batch.
std_msgs/Header header             # same stamp as the stereo images of the frame
uint32 batch_id
string family                      # scene family (experiment group)
uint32 seed
string[] factor_names              # order of ClusterTruth.factor_values
ClusterTruth[] clusters
