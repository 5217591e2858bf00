"""Index layout of the parameter vector ``p`` and the SMA state vector ``s``.

Module-level integer constants are frozen into compiled kernels on purpose: they
are the *layout*, not parameters.  Every physical value travels in ``p``.
Units: temperatures degC, stresses MPa, strain plain fraction, SI otherwise
(lengths m, densities kg/m^3, heat capacities J/(kg K), latent heat J/kg).
"""

# --- parameter vector p -------------------------------------------------
P_M_F = 0  # degC, martensite finish
P_M_S = 1  # degC, martensite start
P_A_S = 2  # degC, austenite start
P_A_F = 3  # degC, austenite finish
P_C_A = 4  # MPa/degC
P_C_M = 5  # MPa/degC
P_SIG_S_CR = 6  # MPa, start of detwinning
P_SIG_F_CR = 7  # MPa, end of detwinning
P_EPS_L = 8  # maximum recoverable strain
P_D_A = 9  # MPa, austenite modulus
P_D_M = 10  # MPa, martensite modulus
P_THETA = 11  # MPa/degC, thermoelastic coefficient
P_CHI = 12  # two-way fraction of twinned martensite acting as detwinned
P_L_H = 13  # J/kg, latent heat
P_RHO_A = 14  # Ohm m, austenite resistivity
P_RHO_M = 15  # Ohm m, martensite resistivity
P_NU = 16  # Poisson ratio
P_DENS_W = 17  # kg/m^3, wire density
P_C_W = 18  # J/(kg K), wire specific heat
P_K_A = 19  # W/(m K), austenite conductivity
P_K_M = 20  # W/(m K), martensite conductivity
P_R1 = 21  # m, wire radius
P_L0 = 22  # m, wire length at zero strain
P_K_MAT = 23  # W/(m K), matrix conductivity
P_C_MAT = 24  # J/(kg K), matrix specific heat
P_DENS_MAT = 25  # kg/m^3, matrix density
P_T_M = 26  # m, sheath thickness
P_R_C = 27  # K m^2/W, wire/matrix contact resistance
P_T_AMB = 28  # degC, ambient
P_XIDOT_FC = 29  # Hz, low-pass cut-off of dxi/dt in the heat balance (5 Hz)
P_SUB_DT = 30  # degC, largest T1 change per SMA sub-step
P_SUB_DSIG = 31  # MPa, largest stress change per SMA sub-step
P_R_LEADS = 32  # Ohm, series resistance of leads (0 for the bare wire)
# derived once from the above by physics.derived.fill (not set by hand)
P_M1 = 33  # kg, wire mass
P_C1 = 34  # J/K, wire heat capacity m1 c1
P_C2 = 35  # J/K, sheath heat capacity m2 c2
P_LN_H1 = 36  # ln(r_h / r1)
P_LN_2H = 37  # ln(r2 / r_h)
N_P = 38

# --- SMA state vector s -------------------------------------------------
S_XI_S = 0  # accepted detwinned fraction (before the two-way split)
S_XI_T = 1  # accepted twinned fraction
S_EPS = 2  # wire strain
S_ZONE = 3  # current model zone, 0..7 (5', 5'', 5''' are 5, 6, 7)
S_M_T1 = 4  # zone memory: T1_i
S_M_SIG = 5  #              sigma_i
S_M_XI_S = 6  #              xi_S_i
S_M_XI_T = 7  #              xi_T_i
S_M_EPS = 8  #              eps_i
S_T1_PREV = 9  # T1 at the last update (the "previous step" of the memory rule)
S_SIG_PREV = 10
S_XIDOT = 11  # 1/s, low-pass filtered dxi/dt (enters the heat balance)
N_S = 12

ZONE_5_COOL_LOAD = 5
ZONE_5_HEAT_LOAD = 6
ZONE_5_COOL_UNLOAD = 7
