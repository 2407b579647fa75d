# One edge of one observed forearm leg (seed Sec. III-B; docs/model.md "Edges of a leg").
# Both normals are oriented so that the leg's interior lies on their negative side (A . n = -R).

# Why an edge is (in)valid (par4_vision.edges.EdgeStatus), in `status`.
uint8 STATUS_OK=0                  # tracked
uint8 STATUS_NO_PREDICTION=1       # not tracked and no prediction to initialise from
uint8 STATUS_OUT_OF_IMAGE=2        # the predicted leg is (mostly) outside the image or behind the camera
uint8 STATUS_NOT_FOUND=3           # the initial search found no leg near the prediction
uint8 STATUS_TOO_FEW_SAMPLES=4     # too few samples with the right contrast and polarity survived the fit
uint8 STATUS_RESIDUAL_TOO_LARGE=5  # the kept samples are too far from the fitted line
uint8 STATUS_INCONSISTENT=6        # the two edges do not enclose a leg of the expected width and direction
uint8 STATUS_BAD_IMAGE=7           # wrong size/type, no camera matrix, or no contrast at all (e.g. all black)
uint8 STATUS_OTHER_EDGE_LOST=8     # this edge was fine but the other edge of the leg was not
uint8 STATUS_DEGENERATE=9          # the leg is seen nearly end-on: too short for its width in the image
uint8 STATUS_JOINTS_DISAGREE=10    # the pair of edges does not fit the leg the joints predict (arm end, closure)

uint8 leg                  # forearm 1..4 (its observed leg i1)
uint8 edge                 # 1 or 2; edge 1 is the one with n . n_hat > 0 (model.md label rule)
float64[3] normal_pixel    # p_n, unit: pixel (u, v) lies on the edge when p_n . (u, v, 1) = 0
float64[3] normal_camera   # c_n = K^T p_n / |K^T p_n|, unit interpretation-plane normal in F_c
float64 residual           # RMS distance of the kept samples to the fitted line [px]
uint32 num_samples         # samples kept by the robust fit
bool valid                 # false: not detected, lost or out of the image; normals are then 0, never NaN
uint8 status               # STATUS_*: OK when valid, else why not
