# Road surface friction per wheel track from one camera frame (SIWNet), beside RoadFriction.
uint8 STATUS_OK=0
uint8 STATUS_LATE=1
uint8 STATUS_ERROR=2
uint8 STATUS_STALE=3
std_msgs/Header header   # the stamp and frame_id of the frame's RoadFriction
string[] track           # the wheel tracks (left, right); the arrays below follow this order
float32[] friction       # f in [0, 1] per track; NaN unless status is OK or LATE
float32[] sigma
float32[] lower          # the highest-density interval at interval_level
float32[] upper
float32 interval_level
uint8 status             # RoadFriction's; ERROR also when a result has no track numbers
string reason            # empty when status is OK
