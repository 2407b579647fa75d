# One edge of one observed forearm leg (seed Sec. III-B; docs/model.md "Edges of a leg").
# Both normals are oriented so that the leg's interior lies on their negative side (A . n = -R).

uint8 leg                  # forearm 1..4 (its observed leg i1)
uint8 edge                 # 1 or 2; edge 1 is the one with n . n_hat > 0 (model.md label rule)
float64[3] normal_pixel    # p_n, unit: pixel (u, v) lies on the edge when p_n . (u, v, 1) = 0
float64[3] normal_camera   # c_n = K^T p_n / |K^T p_n|, unit interpretation-plane normal in F_c
float64 residual           # RMS distance of the kept samples to the fitted line [px]
uint32 num_samples         # samples kept by the robust fit
bool valid                 # false: not detected, lost or out of the image; normals are then 0, never NaN
