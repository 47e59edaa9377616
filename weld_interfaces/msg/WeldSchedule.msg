# A multi-pass schedule for one joint.
std_msgs/Header header
uint32 joint_sequence
string procedure_name
GrooveFeatures groove
WeldPass[] passes
float64 total_cost
float64 cost_passes        # weighted, normalised cost terms
float64 cost_consumable
float64 cost_time
float64 total_consumable_mass  # kg
float64 total_arc_time         # s
string[] runners_up            # one line per runner-up: parameter sets and cost
