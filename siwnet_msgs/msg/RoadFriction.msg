# Road surface friction from one camera frame (SIWNet).
uint8 STATUS_OK=0
uint8 STATUS_LATE=1
uint8 STATUS_ERROR=2
uint8 STATUS_STALE=3
std_msgs/Header header   # stamp: the frame's time; frame_id: the camera's
float32 friction         # f in [0, 1]; NaN unless status is OK or LATE
float32 sigma
float32 lower            # the highest-density interval at interval_level
float32 upper
float32 grip             # the model contract's grip from friction
float32 interval_level
uint8 status
string reason            # empty when status is OK
