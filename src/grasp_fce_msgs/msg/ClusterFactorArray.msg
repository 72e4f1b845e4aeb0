# Per-cluster factors extracted from one stereo frame.
std_msgs/Header header             # stamp and frame_id of the images they came from
uint32 batch_id                    # conveyor batch the frame belongs to (0 = unknown)
string[] factor_names              # leaf names in model order, e.g. e21 .. theta211
ClusterFactors[] clusters
