# Measured minus predicted (RigSample - TwinPrediction), SI units, with alarm flags.
std_msgs/Header header          # stamp = stamp of the RigSample the residual belongs to
float64 swash_angle             # rad, measured minus predicted swashplate angle
float64 flow_a                  # m^3/s, measured minus predicted flow at port A
float64 flow_b                  # m^3/s, measured minus predicted flow at port B
float64 pressure_a              # Pa, measured minus predicted pressure at port A
float64 pressure_b              # Pa, measured minus predicted pressure at port B
float64 shaft_torque            # N m, measured minus predicted shaft torque (NaN without a torque meter)
float64 servo_current           # A, measured minus predicted servo current
float64 case_temperature        # K, measured minus predicted case temperature
bool alarm_swash_angle          # 1 (flag), swashplate angle residual outside its tolerance
bool alarm_flow                 # 1 (flag), a flow residual outside its tolerance
bool alarm_pressure             # 1 (flag), a pressure residual outside its tolerance
bool alarm_current              # 1 (flag), servo current residual outside its tolerance
bool alarm_temperature          # 1 (flag), case temperature residual outside its tolerance
uint32 alarm_count              # 1 (count), alarms raised so far in this run
