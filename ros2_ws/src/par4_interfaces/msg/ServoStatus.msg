# State of the leg-edge visual servo (par4_servo), published every control cycle.

uint8 STATE_IDLE=0         # no goal yet, or waiting for the first edges and joint states
uint8 STATE_SERVOING=1     # V = -lambda N+ e is being commanded
uint8 STATE_CONVERGED=2    # ||e|| below the threshold: zero velocity, holding
uint8 STATE_HOLDING=3      # zero velocity for a recoverable cause (stale input, lost edges, singularity,
                           # a stall that lasted stall_hold_time: reason STALLED)
uint8 STATE_FAULT=4        # zero velocity until the user acts (invalid goal, inconsistent model)
uint8 STATE_SETTLED=5      # ||e|| stopped falling at the floor the image noise explains: the goal is reached
                           # as well as the images allow (the law keeps commanding; reason gives the numbers)
uint8 STATE_STALLED=6      # ||e|| stopped falling above that floor: the goal is not being reached (the law
                           # keeps commanding for stall_hold_time, then HOLDING with reason STALLED; reason
                           # gives the level, the floor and the worst edges)

# Reason codes (par4_servo.status.Reason), listed in `reasons`; `reason` is their text and details.
uint8 REASON_NONE=0
uint8 REASON_NO_GOAL=1
uint8 REASON_NO_JOINT_STATE=2
uint8 REASON_STALE_EDGES=3
uint8 REASON_STALE_JOINTS=4
uint8 REASON_MALFORMED_EDGES=5
uint8 REASON_MALFORMED_JOINTS=6
uint8 REASON_NON_FINITE_INPUT=7
uint8 REASON_NON_UNIT_NORMAL=8
uint8 REASON_SPACES_DISAGREE=9
uint8 REASON_INCONSISTENT_EDGES=10
uint8 REASON_EDGES_DROPPED=11
uint8 REASON_RANK_DEFICIENT=12
uint8 REASON_NACELLE_UNMEASURED=13
uint8 REASON_DECELERATE_FOR_SINGULARITY=14
uint8 REASON_HALT_FOR_SINGULARITY=15
uint8 REASON_VELOCITY_SATURATED=16
uint8 REASON_DECELERATE_FOR_JOINT_BOUND=17
uint8 REASON_HALT_FOR_JOINT_BOUND=18
uint8 REASON_CONVERGED=19
uint8 REASON_INVALID_GOAL=20
uint8 REASON_MODEL_ERROR=21
uint8 REASON_SETTLED=22
uint8 REASON_STALLED=23
uint8 REASON_EDGES_OFF_SIDE=30

std_msgs/Header header     # stamp of the LegEdges message this cycle answers
uint8 state
string reason              # why the servo is in this state (empty while servoing normally)
string feature_space       # "camera" (normalised coordinates) or "pixel"
float64[8] edge_error_sq   # e_ij^T e_ij, leg-major like LegEdges; 0 for edges not used
bool[8] edge_used          # edge took part in N and e this cycle
float64[24] error          # e = s x s*, 3 components per edge, leg-major
float64 error_norm         # ||e|| over the edges used
float64[4] twist           # V = (xdot, ydot, zdot [m/s], omega_z [rad/s]) of C4 in F_b
float64[4] joint_velocities  # commanded qdot after saturation [rad/s], joints q1..q4 in this order: the
                            # data of servo/commands (a driver stops the motors when those stop:
                            # par4_servo README, "Command contract")
float64 condition_number   # cond(N) of the stacked N used this cycle (0 when not computed)
float64 gain               # lambda used this cycle [1/s]
float64 compute_time       # duration of the control step [s]
uint8[] reasons            # the cycle's REASON_* codes, in order (empty while servoing normally)
