# What the twin predicts for one rig sample: the measured quantities of RigSample
# (same names, same SI units), then the model's internal states. NaN = not computed.
std_msgs/Header header          # stamp = stamp of the RigSample this prediction belongs to
float64 swash_angle_cmd         # rad, commanded swashplate angle (the input the twin used)
float64 swash_angle             # rad, predicted swashplate angle
float64 shaft_speed             # rad/s, pump drive shaft
float64 shaft_torque            # N m, predicted pump drive shaft torque
float64 pressure_a              # Pa absolute, port A
float64 pressure_b              # Pa absolute, port B
float64 flow_a                  # m^3/s, out of the pump at port A (negative = into the pump)
float64 flow_b                  # m^3/s, out of the pump at port B (negative = into the pump)
float64 servo_current           # A, servo motor q-axis / DC-equivalent current
float64 servo_speed             # rad/s, servo motor
float64 case_temperature        # K, drain/case oil temperature
float64 servo_voltage           # V, servo motor terminal voltage (q-axis / DC-equivalent)
float64 pressure_drain          # Pa absolute, drain/case volume
float64 pressure_transmission   # Pa absolute, transmission (gear/screw) chamber
float64 pressure_motor_volume   # Pa absolute, servo motor volume
float64 flow_ideal              # m^3/s, geometric (ideal) displacement flow
float64 flow_leak               # m^3/s, total internal and external leakage flow
float64 temperature_port_a      # K, oil at port A
float64 temperature_port_b      # K, oil at port B
float64 temperature_drain       # K, oil in the drain/case volume
float64 temperature_transmission # K, oil in the transmission chamber
float64 temperature_motor_volume # K, oil in the servo motor volume
float64 temperature_heat_sink   # K, heat sink (solid node)
float64 temperature_winding     # K, servo motor winding (solid node)
float64 temperature_motor_shell # K, servo motor shell (solid node)
float64 temperature_pump_housing # K, pump housing (solid node)
float64 power_shaft             # W, mechanical power into the pump shaft
float64 power_electric          # W, electrical power into the servo motor
float64 power_hydraulic         # W, fluid power out of the pump
float64 loss_copper             # W, servo motor copper (winding) loss
float64 loss_rotor              # W, servo motor rotor/iron loss
float64 loss_volumetric         # W, pump volumetric (leakage) loss
float64 loss_mechanical         # W, pump mechanical (friction) loss
float64 loss_gear               # W, gearhead loss
float64 loss_screw              # W, ball screw loss
float64 loss_swash              # W, swashplate bearing/friction loss
float64 efficiency_total        # 1 (dimensionless), fluid power out / (shaft power + servo electrical power)
float64 screw_force             # N, ball screw axial force
float64 load_moment             # N m, swashplate load moment from the pistons
