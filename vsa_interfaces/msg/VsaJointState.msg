# Per-joint state of VSA joints as the controller sees it.
std_msgs/Header header
string[] name
float64[] position              # measured shaft position [rad]
float64[] stiffness             # observed joint stiffness (from measurements only) [N*m/rad]
float64[] position_reference    # the reference being tracked [rad]
float64[] stiffness_reference   # [N*m/rad]
float64[] motor1_reference      # commanded motor positions [rad]
float64[] motor2_reference
bool[] clamped                  # the reference was outside what the model can reach
bool[] learning                 # the joint's model learned from this cycle's sample
uint32[] num_rfs                # receptive fields of the joint's model (per output summed)
