# One periodic HZD walking gait (one step; the next step is the same with legs relabelled).
# Mirrors the gait file format of hzd_core.gait; matrices are flattened row-major.
std_msgs/Header header

string robot                      # e.g. "amber3m"
string model_file                 # robot model file the gait was planned on
string[] coordinates              # names of q, in order (n)
string[] actuated                 # names of the actuated coordinates (m)
float64[] relabel                 # n x n relabelling matrix R of the reset map

string stance_foot                # contact frame names in the model
string swing_foot
string contact_type               # "point" or "flat"

float64 w1                        # cost weights: w1 ||U||^2 + w2 ||S_e||_2^2
float64 w2

uint32 bezier_degree              # p
string[] outputs                  # k output names (the actuated joints)
float64[] alpha                   # k x (p + 1) Bezier coefficients

string PHASE_STATE_LINEAR = "state_linear"
string PHASE_TIME = "time"
string phase_type
float64[] phase_coefficients      # state_linear: theta(q) = c . q
float64 phase_theta_plus          # theta at the start of the step (tau = 0)
float64 phase_theta_minus         # theta at impact (tau = 1)
float64 step_duration             # s

float64[] post_impact_q           # state at the start of the step (n)
float64[] post_impact_dq

# Collocation nodes of one step; the last node is the pre-impact state.
uint32 num_nodes                  # N
float64[] t                       # N
float64[] q                       # N x n
float64[] dq                      # N x n
float64[] ddq                     # N x n
float64[] u                       # N x m joint torques, N m

# Metrics of the solved gait.
float64 saltation_norm            # largest singular value of the extended saltation matrix
float64 torque_cost               # ||U||^2 as in the cost
string solver_status
uint32 iterations
float64 wall_time                 # s
diagnostic_msgs/KeyValue[] extra_metrics

# What travels with the gait so that it means the same on another machine.
string model_sha256               # SHA-256 of the robot model file it was planned on (a controller refuses
                                  # a gait planned on a model other than its own); model_file is only a hint
string targets_yaml               # what was asked for (speed, step length, the wearer, ...), as YAML
uint32 contact_force_width        # columns of contact_force (0: none)
float64[] contact_force           # N x contact_force_width stance-foot forces at the nodes
# The robot description file (docs/robots.md) of a robot that came from one; all "" for a packaged robot
string robot_file                 # its path on the planner's machine (a hint, like model_file)
string robot_file_sha256          # SHA-256 of its content (a controller given another robot file refuses the gait)
string urdf                       # the URDF it names, a path on the planner's machine
string urdf_sha256                # SHA-256 of that URDF's content
