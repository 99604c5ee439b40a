# A symmetric 2x2 Cartesian stiffness matrix of the end effector in the arm's base plane,
# K = [[k11, k12], [k12, k22]] [N/m], with the quality figures of its source.
std_msgs/Header header
float64 k11
float64 k12
float64 k22

# Quality figures. NaN where they do not apply (e.g. for a commanded stiffness).
float64 std_k11               # standard errors of the estimate [N/m]
float64 std_k12
float64 std_k22
float64 residual_rms          # RMS of the force residuals [N]
float64 r_squared             # fraction of force variance explained
float64 condition_number      # of the least-squares design matrix
uint32 n_samples              # samples the estimate is based on
bool positive_definite        # both eigenvalues > 0 (a spring); the estimator publishes only these
float64 orientation_error_deg # major-axis angle to the reference matrix [deg]
string source                 # "commanded", "estimated", "true" ...
