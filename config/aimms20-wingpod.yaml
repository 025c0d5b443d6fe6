# Installation: Aventech AIMMS-20 air-data probe under the RIGHT wing of the UND/WMI King Air B200
# N825ST (Spring 2009 Saudi Arabia project), IMU in the cabin.
# Source: Delene & Kruse, "Performance Evaluation of the Aventech AIMMS20AQ Aircraft Wind System".
wind_node:
  ros__parameters:
    # Sect. 1: probe 5.918 m from the IMU along the wing (x and z offsets negligible, as the paper
    # takes them); right wing -> +y in body FRD.
    lever_arm: [0.0, 5.918, 0.0]
    # Eqs. 1-3 with the 21 March 2009 constants of Table 1 (used for the study's wind solution):
    # [a0, a_alpha, a_beta, b0, b_alpha, b_beta, c0, c_alpha, c_beta]
    flow_angle_model: aventech
    aventech_coefficients: [0.525, 7.569, -1.347, 1.447, 2.085, 11.571, 0.132, -0.0436, 0.0463]
    # The Aventech model gives the angles directly: no further gain or offset.
    alpha_gain: 1.0
    alpha_offset_deg: 0.0
    beta_gain: 1.0
    beta_offset_deg: 0.0
    # The static error is C_p * q_ci (Eq. 3); no further polynomial.
    static_error_poly: [0.0, 0.0, 0.0, 0.0]
    static_error_beta_poly: [0.0, 0.0, 0.0]
    static_error_alpha_poly: [0.0, 0.0, 0.0]
    pressure_delay_s: 0.0
    heading_offset_deg: 0.0
    stagnation_loss: 0.0
    temperature_recovery: 1.0
    moist_air: true
    min_tas: 30.0
    max_flow_angle_deg: 30.0
    ins_max_gap_s: 0.1
    slow_max_gap_s: 2.0
