"""Particle state on one rank: owned rows [0, n_owned) then ghost rows.

Structure of arrays, one NumPy array per field, rows = particles. Capacity
grows by 1.5x. Identity is the global id `gid`; storage order never matters.
Fields (reduced units, D = dim):
  gid      int64 ()     global particle id, fixed for life
  x        f8 (D,)      position [L0]
  v        f8 (D,)      lab-frame velocity [v0]; v^{n+1/2} inside a step
  v_pred   f8 (D,)      velocity read by the pair terms (predicted v^{n+1}) [v0]
  Q        f8 (K, D)    the K sample dumbbell elongations of the particle [L0] (K = 1: Sec. VI model)
  E        f8 ()        internal energy (non-isothermal model) [m_s v0^2; 2D: per unit depth L0]
  E_pred   f8 ()        internal energy read by the pair terms (predicted E^{n+1})
  dEdt     f8 ()        dE/dt of owned rows
  Nd       f8 ()        dumbbell number N_i^d in units of N0 = n0 m/rho0 (1 = uniform) [1]
  Nd_pred  f8 ()        dumbbell number read by the pair terms
  dNddt    f8 ()        dN_i^d/dt of owned rows [N0/lambda_H]
  conf     f8 (D, D)    conformation tensor <Q Q> of the particle's dumbbells [L0^2] (polymer.representation =
                        'conformation': then Q holds passive tracer samples; or the control variate's closed
                        moment, polymer.stress_estimator = 'control_variate')
  Q_shadow f8 (K, D)    shadow samples of the control variate: linear springs driven by the samples' deviates,
                        with conf as their exact second moment [L0] (FENE samples with polymer.stress_estimator =
                        'control_variate' only)
  aux      f8 (W,)      what the pair terms read of every row besides x, v_pred, rho_pred, computed by the
                        owner and sent to the ghosts: [tau (D*D) | theta | Nd_pred | phi], tau = (1/K)
                        sum f(Q) Q Q [L0^2], theta = T/T0, phi = (1/K) sum V(Q)/(kB T); W = D*D (isothermal
                        model without diffusion) or D*D + 3
  rho      f8 ()        density [rho0]
  rho_pred f8 ()        density read by the pair terms [rho0]
  acc      f8 (D,)      dv/dt of owned rows [v0/lambda_H]
  drhodt   f8 ()        drho/dt of owned rows [rho0/lambda_H] (0 with the summation density)
  gradv    f8 (D, D)    SPH velocity gradient (a, b) = d_a v_b of owned rows [1/lambda_H]
  stress_rho2 f8 (D,D)  Pi/rho^2 of every row (scratch)
"""
import numpy as np

# fields that belong to a particle and move with it (sorting, migration, checkpoints)
PARTICLE_FIELDS = ("gid", "x", "v", "v_pred", "Q", "rho", "rho_pred", "acc", "drhodt", "gradv",
                   "E", "E_pred", "dEdt", "Nd", "Nd_pred", "dNddt", "conf", "Q_shadow", "aux")
ENERGY_FIELDS = ("E", "E_pred", "dEdt")        # only with the energy equation (energy.model = non_isothermal)
NUMBER_FIELDS = ("Nd", "Nd_pred", "dNddt")     # only with polymer diffusion
CONFORMATION_FIELDS = ("conf",)                # only with a conformation tensor (d.closed_moment)
SHADOW_FIELDS = ("Q_shadow",)                  # only with the FENE control variate
OPTIONAL_FIELDS = ENERGY_FIELDS + NUMBER_FIELDS + CONFORMATION_FIELDS + SHADOW_FIELDS


class ParticleState:
    def __init__(self, dim, capacity=16, dumbbells_per_particle=1, aux_width=None,
                 optional_fields=ENERGY_FIELDS + NUMBER_FIELDS):
        """optional_fields: the fields of OPTIONAL_FIELDS the models evolve (models.Models.fields); only they
        are allocated, moved and checkpointed (self.fields, self.checkpoint_fields), so the paper's model
        pays nothing for the others."""
        self.dim = dim
        self.K = int(dumbbells_per_particle)
        self.aux_width = dim * dim if aux_width is None else int(aux_width)
        unknown = set(optional_fields) - set(OPTIONAL_FIELDS)
        if unknown:
            raise ValueError(f"ParticleState: unknown optional fields {sorted(unknown)}")
        self.fields = tuple(f for f in PARTICLE_FIELDS if f not in OPTIONAL_FIELDS or f in optional_fields)
        self._scratch = {}
        # a checkpoint also holds the positions of the last list build (the rebuild criterion and the
        # restart's reconstruction of that build read them)
        self.checkpoint_fields = self.fields + ("x_build",)
        self.n_owned = 0
        self.n_ghost = 0
        self._alloc(max(16, capacity))

    def _shapes(self):
        return {k: v for k, v in self._all_shapes().items() if k in self.fields or k not in PARTICLE_FIELDS}

    def _all_shapes(self):
        d = self.dim
        return {
            "gid": ((), np.int64), "x": ((d,), np.float64), "v": ((d,), np.float64),
            "v_pred": ((d,), np.float64), "Q": ((self.K, d), np.float64), "rho": ((), np.float64),
            "E": ((), np.float64), "E_pred": ((), np.float64), "dEdt": ((), np.float64),
            "Nd": ((), np.float64), "Nd_pred": ((), np.float64), "dNddt": ((), np.float64),
            "conf": ((d, d), np.float64), "Q_shadow": ((self.K, d), np.float64),
            "aux": ((self.aux_width,), np.float64),
            "rho_pred": ((), np.float64), "acc": ((d,), np.float64), "drhodt": ((), np.float64),
            "gradv": ((d, d), np.float64), "stress_rho2": ((d, d), np.float64),
            "x_build": ((d,), np.float64),
        }

    def _alloc(self, capacity):
        old = {k: getattr(self, k) for k in self._shapes() if hasattr(self, k)}
        self.capacity = capacity
        for name, (shape, dtype) in self._shapes().items():
            arr = np.zeros((capacity,) + shape, dtype)
            if name in old:
                n = min(len(old[name]), capacity)
                arr[:n] = old[name][:n]
            setattr(self, name, arr)

    def reserve(self, n_rows):
        """Make room for n_rows rows (owned + ghost), growing by 1.5x."""
        if n_rows > self.capacity:
            self._alloc(max(n_rows, int(self.capacity * 1.5) + 1))

    def scratch(self, name, shape):
        """Scratch array `name` of at least shape[0] rows (kept, and grown with the state: not reallocated
        every step); its contents are whatever the last user left."""
        buf = self._scratch.get(name)
        if buf is None or buf.shape[0] < shape[0] or buf.shape[1:] != tuple(shape[1:]):
            buf = np.zeros((max(shape[0], self.capacity),) + tuple(shape[1:]))
            self._scratch[name] = buf
        return buf

    def ones(self, n):
        """n ones, read-only (T/T0 of the isothermal model, N^d without diffusion), not allocated per step."""
        ones = self._scratch.get("ones")
        if ones is None or ones.shape[0] < n:
            ones = self._scratch["ones"] = np.ones(max(n, self.capacity))
        return ones[:n]

    @property
    def n_total(self):
        return self.n_owned + self.n_ghost

    def set_owned(self, gid, x, v, Q, rho, E=None, Nd=None):
        """Owned rows from arrays; Q may be (n, D) (K = 1) or (n, K, D); E, Nd default to 0 and 1."""
        n = len(gid)
        Q = np.asarray(Q).reshape(n, self.K, self.dim)
        self.reserve(n)
        self.n_owned = n
        self.n_ghost = 0
        self.gid[:n] = gid
        self.x[:n] = x
        self.v[:n] = v
        self.v_pred[:n] = v
        self.Q[:n] = Q
        self.rho[:n] = rho
        self.rho_pred[:n] = rho
        self.acc[:n] = 0.0
        self.drhodt[:n] = 0.0
        self.gradv[:n] = 0.0
        if "E" in self.fields:
            self.E[:n] = 0.0 if E is None else E
            self.E_pred[:n] = self.E[:n]
            self.dEdt[:n] = 0.0
        if "Nd" in self.fields:
            self.Nd[:n] = 1.0 if Nd is None else Nd
            self.Nd_pred[:n] = self.Nd[:n]
            self.dNddt[:n] = 0.0

    def field_columns(self, fields):
        """Number of float64 columns of each field in a packed row (gid travels as a bit view)."""
        return [int(np.prod(self._shapes()[f][0], dtype=np.int64)) for f in fields]

    def pack_rows(self, rows, fields=None):
        """Owned rows `rows` as one float64 matrix (for migration messages); ids bit-exact."""
        fields = self.fields if fields is None else fields
        cols = []
        for f, width in zip(fields, self.field_columns(fields)):
            arr = getattr(self, f)[rows]
            if arr.dtype == np.int64:
                arr = arr.view(np.float64)
            cols.append(arr.reshape(len(rows), width))
        return np.hstack(cols) if cols else np.empty((len(rows), 0))

    def remove_and_append(self, keep, packed, fields=None):
        """Keep owned rows where `keep` is True (in order), then append the packed rows; ghosts dropped."""
        fields = self.fields if fields is None else fields
        n_keep = int(np.count_nonzero(keep))
        n_new = packed.shape[0]
        idx = np.nonzero(keep)[0]
        if n_keep < self.n_owned:
            for f in fields:
                arr = getattr(self, f)
                arr[:n_keep] = arr[idx]
        self.reserve(n_keep + n_new)
        col = 0
        for f, width in zip(fields, self.field_columns(fields)):
            arr = getattr(self, f)
            block = np.ascontiguousarray(packed[:, col:col + width])
            if arr.dtype == np.int64:
                block = block.view(np.int64)
            arr[n_keep:n_keep + n_new] = block.reshape((n_new,) + arr.shape[1:])
            col += width
        self.n_owned = n_keep + n_new
        self.n_ghost = 0

    def permute_owned(self, order, fields=None):
        """Reorder owned rows: new row k = old row order[k] (ghosts are dropped)."""
        fields = self.fields if fields is None else fields
        n = self.n_owned
        for name in fields:
            arr = getattr(self, name)
            # np.take copies whole rows (memcpy per row); arr[:n][order] indexes element by element,
            # 4.8x slower at 4e4 rows (3.8 -> 0.8 ms of a rebuild, measured)
            arr[:n] = np.take(arr[:n], order, axis=0)
        self.n_ghost = 0
