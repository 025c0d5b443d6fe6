# Installation: DLR Cessna Grand Caravan 208B, Rosemount 858AJ five-hole probe on a 2 m boom
# ahead of the METPOD under the LEFT wing, IGI AEROcontrol DGPS/IRS in the cabin, 100 Hz.
# Source: Mallaun, Giez & Baumann 2015 (AMT 8, 3177-3196). Where the paper gives no number the
# value is marked ASSUMED.
wind_node:
  ros__parameters:
    # probe - INS reference point, body FRD (x forward, y right, z down), m. ASSUMED geometry:
    # METPOD under the left wing ~3 m outboard, boom tip ~3.5 m ahead of the IRS, ~1 m below it.
    lever_arm: [3.5, -3.0, 1.0]
    flow_angle_model: k_factor
    # Eq. 14: K = 0.0789 + 0.0001 Ma (per degree), valid for Ma < 0.5 and angles < 10 deg.
    k_factor: [0.0789, 0.0001]
    # Sect. 4.2.1: alpha_NB = 0.78 alpha_i (clean); Fig. 5a offset at alpha_i = 0 about 2.5 deg.
    alpha_gain: 0.78
    alpha_offset_deg: 2.5
    # Sect. 4.2.3: beta_NB = 1.04 beta_i; eta_b is fitted per flight (Sect. 2.2), 0 to start.
    beta_gain: 1.04
    beta_offset_deg: 0.0
    # Sect. 4.1: third-order polynomial in q_c; the error is 1-3 hPa over the envelope
    # (IAS < 80 m/s). ASSUMED coefficients giving 100 Pa at q_c = 1000 Pa and 280 Pa at 4000 Pa.
    static_error_poly: [40.0, 0.06, 0.0, 0.0]
    # Fig. 6b: second-order in beta_i, zero at slightly positive beta_i, about -150 Pa at +7 deg,
    # small at -7 deg (asymmetric: probe under the left wing). Read off the figure.
    static_error_beta_poly: [11.25, -9.29, -1.96]
    # Sect. 4.2.2: the alpha dependence was below the sensor's uncertainty and is not applied.
    static_error_alpha_poly: [0.0, 0.0, 0.0]
    # Sect. 5: no time shifts were needed.
    pressure_delay_s: 0.0
    heading_offset_deg: 0.0
    stagnation_loss: 0.0
    # Rosemount 102B housing; ASSUMED recovery factor.
    temperature_recovery: 0.98
    moist_air: true
    min_tas: 30.0
    max_flow_angle_deg: 30.0
    ins_max_gap_s: 0.1
    slow_max_gap_s: 2.0
