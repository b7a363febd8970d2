# Outcome of a mission upload by the MAVLink bridge.

std_msgs/Header header

string plan_id
# MAVLink connection URL the mission was sent to (e.g. udpout:127.0.0.1:14540).
string url
bool success
# Human-readable outcome (error text on failure).
string message
# Number of mission items sent.
uint32 item_count
float64 duration_s
# Paths of mission files written alongside the upload.
string[] exported_files
