# Installation: NSF/NCAR Gulfstream V N677F, radome gust probe, IRS, reference GPS velocities,
# as processed by NCAR nimbus for IDEAS-4 (the RAFdata excerpt in ../shared/data). With this file,
# `windcomp process` on `windcomp import ncar-netcdf` output reproduces NCAR's solution.
# Sources: ../shared/reference/peer-equations.md sections 2 and 5 (nimbus akrd.c, ssrd.c, gust.c).
wind_node:
  ros__parameters:
    # BOOMLENGTH: radome ahead of the IRS along +x, 4.42 m (nimbus/Ranadu GV value).
    lever_arm: [4.42, 0.0, 0.0]
    # akrd.c GV radome-2: alpha = 4.6049 + (ADIFR/q)(18.4376 + 6.7646 Ma), deg; nimbus divides by
    # the raw QCF, which the file lacks: with QCXC this form lies ~0.06 deg below ATTACK.
    # ssrd.c IDEAS-4: beta = -0.05288 + 21.155 BDIFR/q, deg.
    flow_angle_model: radome
    radome_alpha: [4.6049, 18.4376, 6.7646]
    radome_beta: [-0.05288, 21.155, 0.0]
    alpha_gain: 1.0
    alpha_offset_deg: 0.0
    beta_gain: 1.0
    beta_offset_deg: 0.0
    k_factor: [0.0789, 0.0001]
    # PSXC and QCXC are already corrected by nimbus: no static source error here.
    static_error_poly: [0.0, 0.0, 0.0, 0.0]
    static_error_beta_poly: [0.0, 0.0, 0.0]
    static_error_alpha_poly: [0.0, 0.0, 0.0]
    pressure_delay_s: 0.0
    # The stored WDC/WSC match the peer equations once the heading is raised by 0.127 deg
    # (peer-equations.md section 5): true heading = THDG + 0.127, i.e. INS = true - 0.127.
    heading_offset_deg: -0.127
    stagnation_loss: 0.0
    # RTH1 (HARCO, deiced) against ATX over this excerpt: r = 0.9825 +- 0.0006 (fitted here;
    # the file does not carry nimbus's recovery factor).
    temperature_recovery: 0.9825
    moist_air: true
    min_tas: 30.0
    max_flow_angle_deg: 30.0
    # The excerpt is 1 Hz: interpolation may bridge 1 s.
    ins_max_gap_s: 1.5
    slow_max_gap_s: 3.0
