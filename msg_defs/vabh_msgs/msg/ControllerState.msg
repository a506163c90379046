# The VABH controller's configuration, announced when it takes effect.
std_msgs/Header header
# Increments on every accepted change.
uint32 config_id
bool enabled
# The controller's parameters as a JSON object (name -> value).
string parameters
# Order of the discrete controller (2 x number of sections).
uint32 order
# Margins of the loop with its delay (NaN where infinite).
float64 gain_margin_db
float64 phase_margin_deg
float64 delay_margin_s
# First sample index to which this configuration applies (a block boundary).
uint64 effective_from_sample
# "ok", or the latched fault.
string status
