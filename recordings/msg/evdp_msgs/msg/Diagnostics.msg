# Runner health: step timing, sample bookkeeping and a short status text.
std_msgs/Header header          # stamp = wall-clock time the diagnostics were taken
uint64 steps                    # 1 (count), twin steps taken so far
float64 step_time_mean_s        # s, mean wall time per step
float64 step_time_max_s         # s, longest wall time of one step
float64 step_time_p99_s         # s, 99th percentile wall time per step
uint64 overruns                 # 1 (count), steps that took longer than the step size
uint64 samples_received         # 1 (count), rig samples received
uint64 samples_dropped          # 1 (count), rig samples dropped (late, duplicate or queue full)
uint64 unknown_frames           # 1 (count), CAN frames the DBC does not describe
uint64 error_frames             # 1 (count), CAN error frames
float64 real_time_factor        # 1 (ratio), simulated time / wall time
string status                   # text, e.g. "ok", "degraded: ..."
