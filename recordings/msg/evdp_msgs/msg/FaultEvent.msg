# A fault decision of the twin's detector (issue 15): which test crossed its threshold, when,
# and what the fault was isolated as, with its estimated magnitude.
std_msgs/Header header          # stamp = stamp of the rig sample at isolation
string kind                     # text, the test that crossed first (a fault kind, e.g. "sensor.flow_a.bias")
float64 detected_at_s           # s, recording time of the crossing (after the first sample)
string isolated_as              # text, the isolated fault kind (e.g. "pump.leakage")
float64 isolated_at_s           # s, recording time of the isolation
float64 change_at_s             # s, estimated time the fault began
float64 estimate                # in `unit`, the estimated magnitude
string unit                     # text, "%" (relative change), SI unit (bias) or SI unit/s (drift)
float64 statistic               # 1 (log-likelihood ratio), CUSUM statistic at the crossing
float64 threshold               # 1 (log-likelihood ratio), its threshold
