"""The ROS-side runtime every Par4 node shares (the model is par4_description, with no ROS).

Modules: :mod:`.ros_main` (a node's ``main``: init, signals, spin, exit codes), :mod:`.ros_spin`
(the spinner), :mod:`.param_spec` (one parameter schema entry and its validation),
:mod:`.node_params` (the model file as ROS parameters), :mod:`.param_guard`, :mod:`.joint_states`
(JointState -> q), :mod:`.stamps` (stamps in ns, the "closest not after" buffer),
:mod:`.sequence` (lost messages), CDR codecs (:mod:`.cdr`, :mod:`.image_cdr`, :mod:`.edges_cdr`),
and the process helpers of the launcher and the tests (:mod:`.processes`, :mod:`.ros_env`).
Importing this package imports no rclpy; the modules that need it import it when called.
"""
