std_msgs/Header header          # stamp = measurement time at the source
float64 swash_angle_cmd         # rad, commanded swashplate angle
float64 swash_angle             # rad, measured swashplate angle
float64 shaft_speed             # rad/s, pump drive shaft
float64 shaft_torque            # N m, pump drive shaft torque (NaN where the rig has no torque meter)
float64 pressure_a              # Pa absolute, port A
float64 pressure_b              # Pa absolute, port B
float64 flow_a                  # m^3/s, out of the pump at port A (negative = into the pump)
float64 flow_b                  # m^3/s, out of the pump at port B (negative = into the pump)
float64 servo_current           # A, servo motor q-axis / DC-equivalent current
float64 servo_speed             # rad/s, servo motor
float64 case_temperature        # K, drain/case oil temperature
