"""Simulation: wires state, boundaries, kernels, integrator and output.

Time integration (one rate evaluation per step; PHYSICS.md, Eqs. 56-60):
  1. v <- v + dt/2 a^n;  x <- x + dt v;  rho <- rho + dt/2 drho^n        (kick-drift)
     the pair terms of the new step read the predicted v + dt/2 a^n and
     rho + dt/2 drho^n (velocity-Verlet with a DPD-style predictor, because
     the friction and continuity terms depend on v);
  2. Q <- Strang(Q; grad v^n): advection dt/2, exact OU step dt, advection dt/2,
     deviates keyed by (seed, step, gid) -- the exact OU step has no
     Euler-Maruyama variance bias (VALIDATION.md V1);
  3. ghosts refreshed, or the list rebuilt when the displacement relative to the
     imposed shear could have brought a new pair within rc (domain.must_rebuild);
  4. rates a, drho, grad v at the new positions;  v <- v + dt/2 a;  rho <- rho + dt/2 drho.
Forces are pairwise antisymmetric, so total momentum is conserved to round-off
in a periodic box whatever dt.
"""
import json
import math
import time
from pathlib import Path

import numpy as np

from . import __version__, analysis, config as config_mod
from .domain import LeesEdwardsBox, SerialDomain
from .errors import RuntimeGuardError
from .initial import make_initial
from .kernels import integrate, pairs
from .kernels.sph import KERNEL_IDS, kernel_norm
from .state import ParticleState


class Simulation:
    def __init__(self, cfg: dict, out_dir=None, log=print):
        self.cfg = cfg
        self.d = config_mod.resolve(cfg)
        self.log = log
        d = self.d
        self.dim = d.dim
        self.dt = d.dt
        self.seed = np.uint64(cfg["run"]["seed"])
        self.evolve_rho = cfg["sph"]["density"] == "continuity"
        # C4 in the momentum equation; 0 leaves the dumbbells passive (polymer.stress_feedback = false)
        self.C4_momentum = d.C4 if cfg['polymer']['stress_feedback'] else 0.0
        self.kernel_id = KERNEL_IDS[cfg['sph']['kernel']]
        self.cw = kernel_norm(cfg['sph']['kernel'], d.dim, d.cutoff)
        self._q_kernel = integrate.update_dumbbells_2d if d.dim == 2 else integrate.update_dumbbells
        self.shifting = cfg["sph"]["shifting"]
        self._grad_c = np.zeros((0, d.dim))
        self._rows_in = np.empty((0, 8))   # packed-row scratch of the 2D rate kernel
        self._rows_out = np.empty((0, 8))
        self.box = LeesEdwardsBox(d.lengths, d.shear_rate, d.dt)
        self.domain = SerialDomain(self.box, d.cutoff, d.skin)
        self.state = ParticleState(d.dim, capacity=int(d.n_particles * 1.6))
        gid, x, v, Q, rho = make_initial(d, cfg)
        self.state.set_owned(gid, x, v, Q, rho)
        self.step = 0
        self.out_dir = Path(out_dir) if out_dir else None
        self._started = False
        self._t_wall0 = time.monotonic()

    # ------------------------------------------------------------------ core
    @property
    def time(self):
        return self.step * self.dt

    def _neighbours(self):
        st, dom = self.state, self.domain
        if dom.must_rebuild(st, self.step):
            dom.rebuild(st, self.step)
        else:
            dom.update(st, self.step)

    def _rates(self):
        st, d, dom = self.state, self.d, self.domain
        if not self.evolve_rho:
            pairs.compute_density_sum(st.x, st.n_owned, dom.nbr_start, dom.nbr_rows, d.cutoff, self.cw,
                                      self.kernel_id, d.mass, st.rho)
            st.rho_pred[:st.n_owned] = st.rho[:st.n_owned]
            dom.refresh_density(st)
        pairs.compute_stress_rho2(st.rho_pred, st.Q, st.n_total, d.C5, d.C3 - d.pressure_offset, self.C4_momentum,
                                  st.stress_rho2)
        args = (st.x, st.v_pred, st.rho_pred, st.stress_rho2, st.n_owned, dom.nbr_start, dom.nbr_rows,
                d.cutoff, self.cw, self.kernel_id, d.mass, d.visc_a, d.visc_ab, st.acc, st.drhodt, st.gradv)
        if self.dim == 2:
            if self._rows_in.shape[0] < st.capacity:  # grows with the state, not at every rebuild
                self._rows_in = np.empty((st.capacity, 8))
                self._rows_out = np.empty((st.capacity, 8))
            pairs.compute_rates_2d(*args, self._rows_in, self._rows_out, st.n_total, dom.max_row_length)
        else:
            pairs.compute_rates_3d(*args)

    def _shift(self):
        """Particle shifting (sph.shifting > 0): nudge owned rows away from crowded places."""
        st, d, dom = self.state, self.d, self.domain
        n = st.n_owned
        if self._grad_c.shape[0] < n:
            self._grad_c = np.zeros((st.capacity, self.dim))
        pairs.compute_concentration_gradient(st.x, st.rho_pred, n, dom.nbr_start, dom.nbr_rows, d.cutoff,
                                             self.cw, self.kernel_id, d.mass, self._grad_c)
        integrate.shift_particles(st.x, st.v, st.gradv, self._grad_c, n, self.shifting, d.cutoff)

    def start(self):
        """Neighbour list and rates of the initial state (a^0, drho^0, grad v^0)."""
        if self._started:
            return
        self._neighbours()
        self._rates()
        self._started = True

    def advance(self, n_steps):
        """Take n_steps steps without output (the hot loop: numba calls only)."""
        self.start()
        st, d = self.state, self.d
        for _ in range(n_steps):
            n = st.n_owned
            integrate.first_half(st.x, st.v, st.v_pred, st.rho, st.rho_pred, st.acc, st.drhodt, n,
                                 self.dt, self.evolve_rho)
            self._q_kernel(st.Q, st.gradv, st.gid, n, self.dt, 0.5, d.C2, self.seed, np.uint64(self.step))
            self.step += 1
            self._neighbours()
            self._rates()
            integrate.second_half(st.v, st.rho, st.acc, st.drhodt, n, self.dt, self.evolve_rho)
            if self.shifting > 0.0:
                self._shift()

    # ------------------------------------------------------------ observables
    def observables(self):
        st, d = self.state, self.d
        n = st.n_owned
        D = self.dim
        s = integrate.local_sums(st.x, st.v, st.Q, d.mass, n, d.shear_rate, 0.5 * d.lengths[1], st.gradv)
        N = d.n_particles
        D2 = D * D
        QQ = s[:D2].reshape(D, D) / N
        momentum = s[D2 + 2:D2 + 2 + D].copy()
        grad_mean = s[D2 + 2 + D:2 * D2 + 2 + D].reshape(D, D) / N
        kin = s[2 * D2 + 2 + D:].reshape(D, D)  # sum m u u
        rho = st.rho[:n]
        # pair virials of the last rate evaluation: the generic kernel on the same inputs,
        # into scratch rates (the integrator's acc, drhodt, gradv are left alone)
        vir_c = np.zeros((D, D))
        vir_v = np.zeros((D, D))
        pairs.compute_rates(st.x, st.v_pred, st.rho_pred, st.stress_rho2, n, self.domain.nbr_start,
                            self.domain.nbr_rows, d.cutoff, self.cw, self.kernel_id, d.mass, d.visc_a, d.visc_ab,
                            np.empty((n, D)), np.empty(n), np.empty((n, D, D)), vir_c, vir_v)
        V = d.volume
        return {
            "step": self.step, "time": self.time, "strain": d.shear_rate * self.time,
            "shear_rate": d.shear_rate, "le_offset": self.box.offset(self.step),
            "polymer_stress": d.C3 * np.eye(D) - d.C4 * QQ, "QQ_mean": QQ, "Q2_mean": s[D2] / N,
            "shear_rate_sph": grad_mean[1, 0],
            "kinetic_energy": s[D2 + 1], "kinetic_energy_peculiar": 0.5 * np.trace(kin),
            "momentum": momentum,
            "pressure_kinetic": kin / V, "pressure_conservative": vir_c / V, "pressure_friction": vir_v / V,
            "density_min": float(rho.min()) if n else math.inf,
            "density_max": float(rho.max()) if n else -math.inf,
            "n_particles": n, "wall_seconds": time.monotonic() - self._t_wall0,
        }

    def check_state(self):
        st = self.state
        n = st.n_owned
        if n != self.d.n_particles:
            raise RuntimeGuardError(f"lost particles: expected {self.d.n_particles}, found {n}")
        for name in ("x", "v", "Q", "rho"):
            arr = getattr(st, name)[:n]
            if not np.all(np.isfinite(arr)):
                bad = np.nonzero(~np.isfinite(arr.reshape(n, -1)).all(axis=1))[0][:5]
                raise RuntimeGuardError(f"non-finite {name} at step {self.step} (t = {self.time:.4g}) for "
                                        f"particle ids {st.gid[bad].tolist()}: the time step may be too large "
                                        f"(run.dt = {self.dt:.4g})")

    def snapshot_arrays(self):
        """Owned rows with positions wrapped into the box (Lees-Edwards remap applied)."""
        st = self.state
        n = st.n_owned
        x = st.x[:n].copy()
        v = st.v[:n].copy()
        vp = v.copy()
        integrate.wrap_lees_edwards(x, v, vp, n, self.box.lengths, self.box.offset(self.step),
                                    self.box.shear_velocity)
        return st.gid[:n].copy(), x, v, st.Q[:n].copy(), st.rho[:n].copy()

    # ------------------------------------------------------------------- run
    def run(self):
        """Run to run.t_end with output, progress and the closing summary. Returns the summary dict."""
        from .io.snapshot import write_snapshot
        from .io.timeseries import TimeSeriesWriter

        cfg, d = self.cfg, self.d
        out = self.out_dir
        out.mkdir(parents=True, exist_ok=True)
        (out / "snapshots").mkdir(exist_ok=True)
        toml_text = config_mod.to_toml(cfg)
        (out / "config.resolved.toml").write_text(toml_text)
        attrs = {k: (np.asarray(v) if isinstance(v, tuple) else v) for k, v in d.as_dict().items()
                 if k != "si" and v is not None}
        ts = TimeSeriesWriter(out / "timeseries.h5", self.dim, toml_text, attrs, cfg["output"]["flush_seconds"])
        self.log(f"parsph {__version__}: run folder {out}")
        self.log(config_mod.describe(d))
        every = d.timeseries_every
        snap_every = int(round(cfg["output"]["snapshot_every"] / self.dt)) if cfg["output"]["snapshot_every"] > 0 else 0
        snap_steps = {int(round(t / self.dt)) for t in cfg["output"]["snapshot_times"]}
        n_end = d.n_steps
        self._t_wall0 = time.monotonic()
        t_compile = time.monotonic()
        self.start()
        self.log(f"  initial rates (includes numba compilation or cache load): {time.monotonic() - t_compile:.2f} s")
        rows = {k: [] for k in ("time", "polymer_stress", "Q2_mean", "shear_rate_sph", "kinetic_energy_peculiar",
                                "pressure_conservative")}

        def output():
            if self.step % every == 0 or self.step == n_end:
                row = self.observables()
                ts.append(row)
                for k in rows:
                    rows[k].append(row[k])
            if self.step in snap_steps or (snap_every and self.step % snap_every == 0):
                gid, x, v, Q, rho = self.snapshot_arrays()
                write_snapshot(out / "snapshots" / f"snap_{self.step:09d}.h5", gid, x, v, Q, rho,
                               {"step": self.step, "time": self.time, "strain": d.shear_rate * self.time,
                                "le_offset": self.box.offset(self.step), "config": toml_text})

        output()
        prog = cfg["run"]["progress_seconds"]
        t_last = time.monotonic()
        t_loop0 = time.monotonic()
        step_loop0 = self.step
        next_out = {*(range(every, n_end + 1, every)), *(s for s in snap_steps if 0 < s <= n_end)}
        if snap_every:
            next_out |= set(range(snap_every, n_end + 1, snap_every))
        next_out.add(n_end)
        stops = sorted(next_out)
        try:
            for target in stops:
                self.advance(target - self.step)
                self.check_state()
                output()
                now = time.monotonic()
                if prog > 0 and now - t_last >= prog:
                    t_last = now
                    rate = (self.step - step_loop0) * d.n_particles / (now - t_loop0)
                    left = (n_end - self.step) * d.n_particles / rate
                    self.log(f"  step {self.step}/{n_end}  t = {self.time:.3f}/{n_end * self.dt:.3f}  "
                             f"{rate:.3g} particle-steps/s  {format_duration(left)} left")
        finally:
            ts.flush(final=True)
        wall = time.monotonic() - t_loop0
        rate = (self.step - step_loop0) * d.n_particles / max(wall, 1e-9)
        ts_data = {k: np.asarray(v) for k, v in rows.items()}
        summary = analysis.steady_summary(ts_data, self.dim, d.shear_rate, d.C2, d.C4,
                                          cfg["output"]["steady_after"], cfg["output"]["block_time"])
        summary.update(analysis.noise_summary(ts_data, d, cfg["output"]["steady_after"], cfg["output"]["block_time"]))
        summary.update({"particle_steps_per_second": rate, "wall_seconds": wall, "steps": self.step,
                        "neighbour_rebuilds": self.domain.n_builds, "dt": self.dt,
                        "lees_edwards_crossings": [self.domain.crossings_up, self.domain.crossings_down]})
        (out / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2))
        self.log(f"done: {self.step} steps in {format_duration(wall)} ({rate:.3g} particle-steps/s, "
                 f"{self.domain.n_builds} list rebuilds)")
        self.log(analysis.format_summary(summary))
        noise = analysis.format_noise(summary)
        if noise:
            self.log(noise)
        return summary


def format_duration(sec):
    """Seconds as 1h02m03s or 2m03s (progress lines of runs and sweeps)."""
    sec = max(0, int(sec))
    h, r = divmod(sec, 3600)
    m, s = divmod(r, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"


def _jsonable(o):
    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o
