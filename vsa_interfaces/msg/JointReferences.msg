# Position and stiffness references for VSA joints, consumed by lwpr_controller.
std_msgs/Header header
string[] name           # joint (board) names; empty means the controller's joint order
float64[] position      # shaft position references [rad]
float64[] stiffness     # joint stiffness references [N*m/rad]
