# State of the hardware bridge after one board sample (topic `hardware_bridge/status`, published with
# joint_states: every publish_every samples).

std_msgs/Header header    # stamp = sample time (system time when the sample was read)

bool armed                # the bridge may drive the motor (arm service; disarmed at start) [-]
string fault              # latched fault, empty when none; cleared by the reset service [-]
float64 voltage_command   # DAC voltage the latest torque command asked for, before the clip [V]
float64 voltage_applied   # DAC voltage output from this sample on [V]
bool saturated            # the command was clipped to +-voltage_limit [-]
bool watchdog_expired     # the command watchdog: no torque_command within command_timeout, 0 V until
                          # re-armed (the board's own watchdog latches a fault instead) [-]
float64 command_age       # time from the last torque_command's arrival to this sample (inf: none yet) [s]
                          # (in the status of a timeout the board timed: to the board's 0 V)
int64 encoder_counts      # raw hub encoder count (0 at start) [counts]
float64 gauge_volts       # raw strain-gauge reading [V]
int64 missed_samples      # board samples the bridge was too late to read, since start [-]
