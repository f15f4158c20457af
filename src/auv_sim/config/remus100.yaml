# REMUS 100 vehicle description: the one file every node that needs a model reads.
#
# Model: T. Prestero, "Verification of a six-degree of freedom simulation model for the REMUS
# autonomous underwater vehicle", MSc thesis, MIT/WHOI, 2001 ("Prestero" below), in the form
# given by docs/REMUS100.md (cross-checked public reproductions of Prestero's tables).
# Origin at the centre of buoyancy (CB), body axes FRD, SI units, radians.
#
# The paper (Henninger, von Ellenrieder, Biggs, Table 1) quotes Prestero; where it prints a
# different value the entry has a numeric `paper:` field (remus100_paper.yaml uses exactly those),
# where it prints a typo a `paper_note:`.  The differences, in one place:
#   * W: the paper prints "W 320 kg", a typo (Prestero: W = 299 N, m = 30.48 kg).
#   * Yrdot = Nvdot: the paper prints -1.93 kg m; Prestero has +1.93 (used here).  Either sign
#     keeps M symmetric positive definite.
#   * Nrdot unit: the paper prints kg m/rad; it is kg m^2/rad (value -4.88 agrees).
#   * Origin: the paper assumes the CG at the geometric centre, at the origin (three planes of
#     symmetry); Prestero (used here) puts the origin at the CB with the CG 1.96 cm below it,
#     which gives the hydrostatic roll/pitch restoring moments.
#   * Actuation: the paper abstracts the actuators as generalised forces X, M, N with a 7 N
#     thrust limit (used here); Prestero models propeller and fins (3.86 N at 1500 rpm).
#     The paper gives no moment limits: the ones below are derived from Prestero's fin lift.
#   * The paper lists only the mass, inertia and added-mass entries; every hydrodynamic entry
#     below is Prestero's.
# Every hydrodynamic coefficient is a lumped ("summed") coefficient of Prestero's force
# equations: e.g. Muw = Munk moment + body lift + fin lift.  auv_sim.remus100 splits them into
# C(nu) (rigid body + added mass, from M) and D(nu) (the rest: drag and lift), exactly.
#
# Entry format: name: {value, unit, source[, paper, paper_note, note]}.  Every entry is required.

vehicle: REMUS 100
reference: >-
  T. Prestero, Verification of a six-degree of freedom simulation model for the REMUS
  autonomous underwater vehicle, MSc thesis, MIT/WHOI Joint Program, 2001; values as tabulated
  in docs/REMUS100.md.

parameters:
  # --- mass properties ------------------------------------------------------------------------
  W:   {value: 299.0, unit: N, source: Prestero 2001 (weight),
        paper_note: "printed as 320 kg, a typo (m = 30.48 kg); remus100_paper.yaml keeps 299 N"}
  B:   {value: 306.0, unit: N, source: Prestero 2001 (buoyancy, ~7 N positively buoyant),
        note: "308 N and 302.3 N are also quoted; set B = W for the neutral variant"}
  m:   {value: 30.48, unit: kg, source: "Prestero 2001, m = W / g"}
  x_G: {value: 0.0, unit: m, source: Prestero 2001 (CG relative to CB)}
  y_G: {value: 0.0, unit: m, source: Prestero 2001 (CG relative to CB)}
  z_G: {value: 0.0196, unit: m, source: Prestero 2001 (CG 1.96 cm below CB),
        paper: 0.0, paper_note: "CG at the geometric centre, the origin (section 2)"}
  x_B: {value: 0.0, unit: m, source: origin at the CB (Prestero's body frame)}
  y_B: {value: 0.0, unit: m, source: origin at the CB (Prestero's body frame)}
  z_B: {value: 0.0, unit: m, source: origin at the CB (Prestero's body frame)}
  Ixx: {value: 0.177, unit: kg m^2, source: Prestero 2001; paper Table 1 (1.77e-1)}
  Iyy: {value: 3.45, unit: kg m^2, source: Prestero 2001; paper Table 1}
  Izz: {value: 3.45, unit: kg m^2, source: Prestero 2001; paper Table 1}
  L:   {value: 1.33, unit: m, source: Prestero 2001 (hull length)}
  d:   {value: 0.191, unit: m, source: Prestero 2001 (hull diameter)}

  # --- added mass (M_A = -[these]) -----------------------------------------------------------
  Xudot: {value: -0.93, unit: kg, source: Prestero 2001; paper Table 1 (-9.30e-1)}
  Yvdot: {value: -35.5, unit: kg, source: Prestero 2001; paper Table 1 (-3.55e1)}
  Zwdot: {value: -35.5, unit: kg, source: Prestero 2001; paper Table 1 (-3.55e1)}
  Kpdot: {value: -0.0704, unit: kg m^2/rad, source: Prestero 2001; paper Table 1 (-7.04e-2)}
  Mqdot: {value: -4.88, unit: kg m^2/rad, source: Prestero 2001; paper Table 1}
  Nrdot: {value: -4.88, unit: kg m^2/rad, source: Prestero 2001; paper Table 1,
          paper_note: "unit printed as kg m/rad (typo); the value agrees"}
  Yrdot: {value: 1.93, unit: kg m/rad, source: Prestero 2001, paper: -1.93}
  Nvdot: {value: 1.93, unit: kg m, source: Prestero 2001, paper: -1.93}
  Zqdot: {value: -1.93, unit: kg m/rad, source: Prestero 2001; paper Table 1}
  Mwdot: {value: -1.93, unit: kg m, source: Prestero 2001; paper Table 1}

  # --- hydrodynamic (summed) coefficients: Prestero 2001, all quadratic in nu ------------------
  Xuu: {value: -1.62, unit: kg/m, source: Prestero 2001 (axial drag)}
  Yvv: {value: -1310.0, unit: kg/m, source: Prestero 2001 (crossflow drag),
        note: "-131 in some sources; hull symmetry suggests Yvv = Zww (REMUS100.md)"}
  Zww: {value: -131.0, unit: kg/m, source: Prestero 2001 (crossflow drag)}
  Kpp: {value: -0.130, unit: kg m^2/rad^2, source: Prestero 2001 (rolling resistance)}
  Mww: {value: 3.18, unit: kg, source: Prestero 2001 (crossflow drag)}
  Mqq: {value: -188.0, unit: kg m^2/rad^2, source: Prestero 2001 (crossflow drag),
        note: "-9.40 in some sources"}
  Nvv: {value: -3.18, unit: kg, source: Prestero 2001 (crossflow drag)}
  Nrr: {value: -94.0, unit: kg m^2/rad^2, source: Prestero 2001 (crossflow drag),
        note: "-9.40 in some sources"}
  Yrr: {value: 0.632, unit: kg m/rad^2, source: Prestero 2001 (crossflow drag)}
  Zqq: {value: -0.632, unit: kg m/rad^2, source: Prestero 2001 (crossflow drag)}
  Yuv: {value: -28.6, unit: kg/m, source: Prestero 2001 (body + fin lift)}
  Zuw: {value: -28.6, unit: kg/m, source: Prestero 2001 (body + fin lift)}
  Yur: {value: 5.22, unit: kg/rad, source: Prestero 2001 (added mass + fin lift)}
  Zuq: {value: -5.22, unit: kg/rad, source: Prestero 2001 (added mass + fin lift)}
  Muw: {value: 24.0, unit: kg, source: Prestero 2001 (Munk moment + body and fin lift)}
  Nuv: {value: -24.0, unit: kg, source: Prestero 2001 (Munk moment + body and fin lift)}
  Muq: {value: -2.00, unit: kg m/rad, source: Prestero 2001 (added mass + fin lift)}
  Nur: {value: -2.00, unit: kg m/rad, source: Prestero 2001 (added mass + fin lift)}
  Xwq: {value: -35.5, unit: kg/rad, source: Prestero 2001 (added mass cross term, = Zwdot)}
  Xvr: {value: 35.5, unit: kg/rad, source: Prestero 2001 (added mass cross term, = -Yvdot)}
  Xqq: {value: -1.93, unit: kg m/rad, source: Prestero 2001 (added mass cross term, = Zqdot)}
  Xrr: {value: -1.93, unit: kg m/rad, source: Prestero 2001 (added mass cross term, = -Yrdot)}
  Ywp: {value: 35.5, unit: kg/rad, source: Prestero 2001 (added mass cross term, = -Zwdot)}
  Zvp: {value: -35.5, unit: kg/rad, source: Prestero 2001 (added mass cross term, = Yvdot)}
  Ypq: {value: 1.93, unit: kg m/rad, source: Prestero 2001 (added mass cross term, = -Zqdot)}
  Zrp: {value: 1.93, unit: kg m/rad, source: Prestero 2001 (added mass cross term, = Yrdot)}
  Mrp: {value: 4.86, unit: kg m^2/rad^2, source: Prestero 2001 (added mass cross term),
        note: "Kpdot - Nrdot = 4.81; the 0.05 remainder is kept (in D) as Prestero quotes it"}
  Npq: {value: -4.86, unit: kg m^2/rad^2, source: Prestero 2001 (added mass cross term),
        note: "-(Kpdot - Mqdot) = -4.81; remainder kept in D"}
  Mvp: {value: -1.93, unit: kg m/rad, source: Prestero 2001 (added mass cross term, = -Nvdot)}
  Nwp: {value: -1.93, unit: kg m/rad, source: Prestero 2001 (added mass cross term, = Mwdot)}

  # --- actuators (generalised forces, body frame) --------------------------------------------
  # Fin lift per Prestero: force/moment = coeff * u^2 * delta.  The moment limits are the fin
  # moments at fin_max and u_ref; Y_max, Z_max, K_max only matter in the fully actuated mode.
  X_max: {value: 7.0, unit: N, source: "paper section 3 (maximum thrust 7 N)",
          note: "Prestero's propeller gives ~3.86 N at 1500 rpm"}
  Muu_ds: {value: -6.15, unit: kg/rad, source: Prestero 2001 (stern plane pitch moment)}
  Nuu_dr: {value: -6.15, unit: kg/rad, source: Prestero 2001 (rudder yaw moment)}
  Yuu_dr: {value: 9.64, unit: kg/(m rad), source: Prestero 2001 (rudder sway force)}
  Zuu_ds: {value: -9.64, unit: kg/(m rad), source: Prestero 2001 (stern plane heave force)}
  fin_max: {value: 0.3490658503988659, unit: rad, source: "20 deg, fin saturation of Fossen's MSS remus100.m (max_ui)"}
  u_ref: {value: 1.5, unit: m/s, source: "Prestero 2001: steady speed ~1.54 m/s at 1500 rpm (rounded down)"}
  M_max: {value: 4.8302, unit: N m, source: "derived: |Muu_ds| u_ref^2 fin_max = 6.15 * 1.5^2 * 0.349 (no margin)"}
  N_max: {value: 4.8302, unit: N m, source: "derived: |Nuu_dr| u_ref^2 fin_max = 6.15 * 1.5^2 * 0.349 (no margin)"}
  # Fully actuated limits (hypothetical thrusters): sized so that every goal of the documented
  # envelope (auv_planner README: |pitch| <= 50 deg, any roll, any yaw) has a finite T_f.  Rule: twice
  # the largest hydrostatic load of the axis over all attitudes, so the vehicle holds any attitude
  # and depth with as much again left to manoeuvre (the former 7 N heave limit equalled the 7 N net
  # buoyancy: no depth change was feasible).  Pitch and yaw keep the fin limits (M_max, N_max),
  # which bound the envelope's pitch: z_G W sin(50 deg) = 4.49 N m < 4.83 N m.
  Y_max: {value: 14.0, unit: N, source: "choice (fully actuated mode): 2 |W - B| = 2 x 7 N (net buoyancy in any attitude, twice)",
          note: "was 7 N; rudder lift at u_ref would give |Yuu_dr| u_ref^2 fin_max = 7.57 N, and none at rest"}
  Z_max: {value: 14.0, unit: N, source: "choice (fully actuated mode): 2 |W - B| = 2 x 7 N (net buoyancy in any attitude, twice)",
          note: "was 7 N = the net buoyancy itself, so any depth change had no finite T_f"}
  K_max: {value: 11.7, unit: N m, source: "choice (fully actuated mode): 2 z_G W = 2 x 5.86 N m (the largest righting moment, twice)",
          note: "was 1 N m, which held only ~10 deg of heel against the z_G W = 5.86 N m/rad righting moment"}
