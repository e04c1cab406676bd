"""Names, units and descriptions of every dataset parsph writes (one canonical name per quantity)."""

SCHEMA_VERSION = 2  # 2: polymer_stress_raw, stress_variance_ratio

# name: (units, description); D = space dimension; units are the paper's reduced units
TIMESERIES = {
    "step": ("1", "integer time step"),
    "time": ("lambda_H", "simulated time t = step * dt"),
    "strain": ("1", "imposed shear strain gamma(t) of the protocol (steady: gdot t)"),
    "shear_rate": ("1/lambda_H", "imposed shear rate gdot(t) of the protocol"),
    "le_offset": ("L0", "Lees-Edwards x offset of the upper image, (Ly gamma(t)) mod Lx"),
    "polymer_stress": ("rho0 v0^2", "polymer pressure tensor, particle average of C3 theta nhat 1 - C4 nhat tau with "
                       "tau = (1/K) sum f(Q) Q Q (isothermal model: C3 1 - C4 <Q Q>; Eq. 64 sign: tau_xy = -eta_p gdot), "
                       "shape (n, D, D)"),
    "polymer_stress_raw": ("rho0 v0^2", "polymer_stress with the samples' own mean tau = (1/K) sum f(Q) Q Q, "
                           "whatever the momentum equation reads (polymer.stress_estimator = 'control_variate': "
                           "the estimate without variance reduction; conformation tensor: of the passive "
                           "tracers), shape (n, D, D)"),
    "stress_variance_ratio": ("1", "variance over particles of the raw tau_xy over that of the tau_xy the momentum "
                              "equation reads: the variance-reduction factor of the control variate (1 for the "
                              "sample mean; inf when the latter is uniform)"),
    "QQ_mean": ("L0^2", "particle average <Q_a Q_b> (control variate: its estimate c + (1/K) sum (Q Q - S S); "
                "conformation tensor: of c), shape (n, D, D)"),
    "Q2_mean": ("L0^2", "particle average <Q.Q>"),
    "shear_rate_sph": ("1/lambda_H", "particle average of the SPH velocity gradient d v_x / d y seen by Q"),
    "kinetic_energy": ("rho0 L0^D v0^2", "sum_i m v_i^2 / 2 (lab frame)"),
    "kinetic_energy_peculiar": ("rho0 L0^D v0^2", "sum_i m (v_i - gdot (y_i - Ly/2) e_x)^2 / 2"),
    "momentum": ("rho0 L0^D v0", "total momentum sum_i m v_i, shape (n, D)"),
    "pressure_kinetic": ("rho0 v0^2", "kinetic pressure tensor sum m u u / V, u = v - gdot (y - Ly/2) e_x, shape (n, D, D)"),
    "pressure_conservative": ("rho0 v0^2", "pair virial sum x_ij,a f_ij,b of the pressure and polymer forces / V, shape (n, D, D); component [1, 0] is the flux of x momentum across y planes"),
    "pressure_friction": ("rho0 v0^2", "pair virial sum x_ij,a f_ij,b of the friction forces / V, shape (n, D, D); [1, 0] = -eta_eff gdot for a Newtonian solvent (friction is not central in 2D)"),
    "temperature_mean": ("T0", "particle average temperature T/T0 (1 in the isothermal model)"),
    "internal_energy": ("rho0 L0^D v0^2", "sum_i E_i (non-isothermal model; 0 when isothermal; 2D: per unit depth L0)"),
    "total_energy": ("rho0 L0^D v0^2", "kinetic_energy + internal_energy (conserved without shear in the non-isothermal model)"),
    "entropy": ("rho0 L0^D v0^2 / T0", "sum_i [m c_v ln T_i - m R ln rho_i + kB N_i (1 - ln n_i) - N_i <V(Q)>/T_i] "
                "(Eq. 44, ideal solvent), up to a constant; NaN in the isothermal model"),
    "dumbbell_number": ("N0", "total dumbbell number sum_i N_i^d in units of N0 = n0 m/rho0 (conserved)"),
    "fene_scheme_acts": ("1", "FENE: cumulative count of sample updates whose explicit predictor reached |Q| >= Q0 "
                         "(where the semi-implicit corrector kept |Q| < Q0); 0 for Hookean springs"),
    "density_min": ("rho0", "smallest particle density"),
    "density_max": ("rho0", "largest particle density"),
    "n_particles": ("1", "global particle count"),
    "wall_seconds": ("s", "wall-clock seconds since the run started"),
}

# written when the run has walls (walls.kind != 'none'); B = the number of solid bodies (channel: 2,
# bottom then top)
TIMESERIES_WALLS = {
    "wall_force": ("rho0 L0^(D+1) / lambda_H^2", "force of the fluid on each solid body (pressure, polymer and "
                   "friction pair terms; 2D: per unit depth L0), shape (n, B, D); channel: [bottom, top]"),
    "wall_shear_stress": ("rho0 v0^2", "x force of the fluid on each body over its wetted area (a wall's Lx, a "
                          "cylinder's 2 pi R; times Lz in 3D), shape (n, B); the steady plane Couette value is "
                          "+-eta U/H"),
    "wall_torque": ("rho0 L0^(D+2) / lambda_H^2", "z torque of the fluid on each cylinder about its axis (2D: per "
                    "unit depth L0; 3D: over Lz), shape (n, B); NaN for a plane wall (a periodic plane has no "
                    "lever arm); positive counter-clockwise"),
}

# rank of one time-series row beyond the scalar: 1 = (D,), 2 = (D, D); integer datasets
TIMESERIES_ROW_RANK = {"polymer_stress": 2, "polymer_stress_raw": 2, "QQ_mean": 2, "momentum": 1, "pressure_kinetic": 2,
                       "pressure_conservative": 2, "pressure_friction": 2}
TIMESERIES_INTEGER = ("step", "n_particles")


def timeseries_row_shape(name, dim, bodies=0):
    """Shape of one row of time-series dataset `name` in `dim` dimensions (with `bodies` solid bodies)."""
    if name == "wall_force":
        return (bodies, dim)
    if name in ("wall_shear_stress", "wall_torque"):
        return (bodies,)
    return (dim,) * TIMESERIES_ROW_RANK.get(name, 0)


SNAPSHOT = {
    "id": ("1", "global particle id (rows sorted by id)"),
    "r": ("L0", "position, wrapped into the box, shape (N, D)"),
    "v": ("v0", "lab-frame velocity, shape (N, D)"),
    "Q": ("L0", "dumbbell elongation, shape (N, D), or (N, K, D) with K > 1 dumbbells per particle"),
    "rho": ("rho0", "density"),
    "temperature": ("T0", "temperature T/T0 (1 in the isothermal model)"),
    "dumbbell_number": ("N0", "dumbbell number N_i^d in units of N0 = n0 m/rho0"),
    "dumbbell_density": ("n0", "dumbbell number density n_i^d/n0 = N_i^d rho_i (Eq. 50; 1 when n^d = n0, Eq. 60)"),
}
# written when the model has them
SNAPSHOT_OPTIONAL = {
    "body": ("1", "-1 for a fluid particle, else the solid body the particle belongs to (runs with walls or "
                  "cylinders: bottom and top wall, then the cylinders, as in wall_force); solid rows follow the "
                  "fluid's ids, with the body's velocity, the density extrapolated from the fluid, Q = 0"),
    "Q2": ("L0^2", "<Q^2> of the particle: the mean |Q|^2 of its dumbbells, or tr c with the conformation "
                   "tensor (0 for a solid particle); the field to colour particles by"),
    "conformation": ("L0^2", "conformation tensor <Q Q> of the particle's dumbbells, shape (N, D, D) "
                             "(polymer.representation = 'conformation'; Q then holds passive tracers)"),
}
