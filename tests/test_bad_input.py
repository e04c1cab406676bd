"""Bad input is refused with a ConfigError before any work, never a traceback later (issue 12).

`python -m parsph check` runs config.load_discretised + config.resolve, so everything refused here is
refused by `check` as by `run`. Suggestions in messages ("use KEY = VALUE") are values the checks accept.
"""
import math
import re
import subprocess
import sys

import numpy as np
import pytest

from parsph import config
from parsph.errors import ConfigError

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"

def refusal(sets, path=None):
    """The ConfigError message of load + resolve (what `check` does), or None if accepted."""
    try:
        config.resolve(config.load(path, sets))
    except ConfigError as e:
        return str(e)
    return None


def refused(sets, path=None):
    msg = refusal(sets, path)
    assert msg is not None, f"{sets} accepted"
    return msg


# ---------------------------------------------------------------- 1. seeds


@pytest.mark.parametrize("seed", ["-1", str(2 ** 64), str(2 ** 70), "-9223372036854775808"])
def test_seed_outside_uint64_is_refused(seed):
    msg = refused([f"run.seed={seed}"])
    assert "run.seed" in msg and "[0, 2^64 - 1]" in msg, msg


@pytest.mark.parametrize("seed", [0, 2 ** 63, 2 ** 64 - 1])
def test_seeds_at_the_ends_of_the_range_work_and_round_trip(seed):
    cfg = config.load(assignments=[f"run.seed={seed}"])
    assert int(np.uint64(cfg["run"]["seed"])) == seed  # what Simulation and make_initial do with it
    again = config.load(text=config.to_toml(cfg))  # the resolved file and the checkpoint's configuration
    assert again["run"]["seed"] == seed


# ---------------------------------------------------------------- 2. nan, inf and negative lists


@pytest.mark.parametrize("sets, needle", [
    (["output.snapshot_times=[nan]"], "output.snapshot_times"),
    (["output.snapshot_times=[0.1, inf]"], "output.snapshot_times"),
    (["output.snapshot_times=[-inf]"], "output.snapshot_times"),
    (["output.snapshot_times=[0.5, -0.1]"], "snapshot times must be >= 0"),
    (["box.lengths=[nan, 1.0]"], "box.lengths"),
    (["box.lengths=[1.0, inf]"], "box.lengths"),
    (["box.lengths=[1.0, -1.0]"], "box.lengths"),
    (["box.lengths=[1e-300, 1e-300]"], "box.lengths"),
    (["box.lengths=[1e200, 1e200]"], "box.lengths"),
    (["output.snapshot_times=[1e400]"], "output.snapshot_times"),  # TOML reads 1e400 as inf
])
def test_non_finite_or_negative_list_entries_are_refused(sets, needle):
    assert needle in refused(sets)


def test_nan_in_a_config_file_is_refused(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[output]\nsnapshot_times = [0.1, nan]\n")
    assert "output.snapshot_times" in refused([], p)


def test_huge_integer_for_a_float_key_is_refused():
    assert "run.t_end" in refused(["run.t_end=1" + "0" * 400])
    assert "output.snapshot_times" in refused(["output.snapshot_times=[1" + "0" * 400 + "]"])


# ---------------------------------------------------------------- 3. sizes that cannot be allocated


@pytest.mark.parametrize("n", ["1e20", str(2 ** 53 + 1), str(10 ** 30)])
def test_particle_count_beyond_any_machine_is_refused(n):
    msg = refused([f"sph.n_particles={n}"])
    assert "sph.n_particles" in msg and "2^53" in msg and "machine" in msg, msg
    assert "2^53" in config.SCHEMA["sph"]["n_particles"].doc


def test_total_sample_dumbbells_are_bounded():
    msg = refused(["polymer.dumbbells_per_particle=1e13"])
    assert "polymer.dumbbells_per_particle" in msg and "2^53" in msg, msg


@pytest.mark.parametrize("sets, needle", [
    (["run.t_end=1e300"], "run.t_end"),
    (["run.t_end=1.7e308"], "run.t_end"),
    (["run.dt=1e-300"], "run.t_end"),
    (["run.dt=5e-324"], "run.t_end"),
    (["lees_edwards.shear_rate=1e300"], "automatic dt"),
    (["lees_edwards.shear_rate=-1.7e308"], "automatic dt"),
    (["lees_edwards.protocol=oscillatory", "lees_edwards.shear_rate=0", "lees_edwards.strain_amplitude=1e300",
      "lees_edwards.angular_frequency=1e300"], "automatic dt"),
    (["output.timeseries_every=1.7e308"], "output.timeseries_every"),
    (["output.timeseries_every=-1.7e308"], "output.timeseries_every"),
    (["output.snapshot_every=1e300"], "output.snapshot_every"),
    (["output.snapshot_times=[1e308]"], "output.snapshot_times"),
    (["run.t_end=1e6", "output.timeseries_every=0"], "time-series rows"),
    (["run.t_end=1e6", "output.checkpoint_every_steps=1"], "checkpoints"),
    (["run.t_end=1e6", "output.snapshot_every=6e-4"], "snapshots"),
])
def test_step_and_output_counts_that_overflow_are_refused(sets, needle):
    msg = refused(sets)
    assert needle in msg, msg


def test_output_count_suggestions_are_accepted():
    for sets in (["run.t_end=1e6", "output.timeseries_every=0"], ["run.t_end=1e6", "output.checkpoint_every_steps=1"],
                 ["run.t_end=1e6", "output.snapshot_every=6e-4"], ["run.t_end=1e300"],
                 ["output.block_time=1e-9"]):
        refused(sets)
        assert follow(sets) == [], sets


# -------------------------------------------------- arithmetic on extreme values: refused, not crashed

EXTREME_FLOATS = ["0.0", "-1.0", "1e-300", "1e300", "1.7e308", "-1.7e308", "5e-324"]
EXTREME_INTS = ["0", "-1", str(2 ** 63 - 1), str(-2 ** 63), str(2 ** 64), "1e20"]
EXTREME_LISTS = ["[nan]", "[inf]", "[-1.0]", "[1e308]", "[1e308, 1e308]", "[1e-300, 1e-300]", "[5e-324, 1]"]
BASES = {
    "paper": [],
    "fene": ["polymer.spring=fene"],
    "full": ["energy.model=non_isothermal", "polymer.diffusion=true"],
    "reduced": ["fluid.input_units=reduced"],
    "conformation": ["polymer.representation=conformation"],
    "oscillatory": ["lees_edwards.protocol=oscillatory", "lees_edwards.shear_rate=0",
                    "lees_edwards.strain_amplitude=1", "lees_edwards.angular_frequency=1"],
}


@pytest.mark.parametrize("base", BASES)
def test_extreme_values_of_every_key_give_a_config_error(base):
    """Every numeric key at the ends of the float/integer range: accepted or a ConfigError, nothing else."""
    crashes = []
    for section, keys in config.SCHEMA.items():
        for key, p in keys.items():
            values = {float: EXTREME_FLOATS, int: EXTREME_INTS, list: EXTREME_LISTS}.get(p.kind, [])
            for v in values:
                sets = BASES[base] + [f"{section}.{key}={v}"]
                try:
                    config.resolve(config.load(assignments=sets))
                except ConfigError:
                    pass
                except Exception as e:  # noqa: BLE001 - the point of the test
                    crashes.append(f"{section}.{key}={v}: {type(e).__name__}: {e}")
    assert not crashes, "\n".join(crashes)


# ---------------------------------------------------------------- 4./5. the CONFIG file itself


def test_hdf5_file_as_config_says_what_it_is(tmp_path):
    h5py = pytest.importorskip("h5py")
    p = tmp_path / "ckpt_000000000100.h5"
    with h5py.File(p, "w") as f:
        f.attrs["config"] = "[run]\nt_end = 1.0\n"
        f["x"] = np.arange(100.0)
    msg = refused([], p)
    assert "looks like an HDF5 file" in msg and "--restart FILE" in msg and "TOML text file" in msg, msg


def test_hdf5_signature_after_a_user_block(tmp_path):
    p = tmp_path / "user_block.h5"
    p.write_bytes(b"a" * 512 + HDF5_SIGNATURE + b"\0" * 100)
    assert "looks like an HDF5 file" in refused([], p)


@pytest.mark.parametrize("data", [b"\xff\xfe[\x00r\x00u\x00n\x00]\x00", b"[run]\nt_end = 1.0\n\x00\x01\x02",
                                  b"[run]\n# caf\xe9\nt_end = 1.0\n", bytes(range(256)) * 4])
def test_binary_or_non_utf8_config_is_not_a_text_file(tmp_path, data):
    p = tmp_path / "c.toml"
    p.write_bytes(data)
    msg = refused([], p)
    assert "is not a UTF-8 text file" in msg and str(p) in msg, msg


def test_non_utf8_byte_after_a_long_valid_head(tmp_path):
    p = tmp_path / "c.toml"
    p.write_bytes(b"# " + b"x" * 70000 + b"\n[run]\nt_end = 1.0 # \xe9\n")
    assert "is not a UTF-8 text file" in refused([], p)


def test_utf8_config_with_non_ascii_comment_is_fine(tmp_path):
    p = tmp_path / "c.toml"
    p.write_bytes("# Español, Flekkøy\n[run]\nt_end = 3.0\n".encode())
    assert config.load(p)["run"]["t_end"] == 3.0


def test_directory_as_config_says_it_is_a_directory(tmp_path):
    msg = refused([], tmp_path)
    assert "is a directory" in msg and "--out" in msg and "not found" not in msg, msg
    assert "not found" in refused([], tmp_path / "missing.toml")


def test_unreadable_config_gets_a_clean_message(tmp_path, monkeypatch):
    p = tmp_path / "c.toml"
    p.write_text("[run]\nt_end = 1.0\n")
    real_open = type(p).open

    def denied(self, *args, **kwargs):
        if self == p:
            raise PermissionError(13, "Permission denied", str(self))
        return real_open(self, *args, **kwargs)
    monkeypatch.setattr(type(p), "open", denied)
    msg = refused([], p)
    assert "cannot be read" in msg and "Permission denied" in msg, msg


def test_checkpoint_text_that_is_not_toml_is_a_config_error():
    with pytest.raises(ConfigError, match="not valid TOML"):
        config.load(text="[run\nt_end = ")


def parsph(*args):
    return subprocess.run([sys.executable, "-m", "parsph", *args], capture_output=True, text=True, timeout=300)


def test_cli_check_refuses_bad_files_and_values_with_exit_2(tmp_path):
    h5 = tmp_path / "timeseries.h5"
    h5.write_bytes(HDF5_SIGNATURE + b"\0" * 200)
    for args, needle in ((["check", str(h5)], "looks like an HDF5 file"),
                         (["check", str(tmp_path)], "is a directory"),
                         (["check", "--set", "run.seed=-1"], "run.seed"),
                         (["check", "--set", "sph.n_particles=1e20"], "2^53")):
        r = parsph(*args)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert r.stderr.startswith("parsph: error:") and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = parsph("run", "--out", str(tmp_path / "r"), str(h5))
    assert r.returncode == 2 and "looks like an HDF5 file" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "r").exists()


# ---------------------------------------------------------------- 6. suggestions the checks accept

SECTION_OF = {key: section for section, keys in config.SCHEMA.items() for key in keys}


def suggestions(msg):
    """The alternatives after 'use ' in a message: lists of 'section.key=value' (bare keys completed)."""
    if "use " not in msg:
        return []
    out = []
    for alt in re.split(r",? or ", msg.split("use ", 1)[1]):
        pairs = re.findall(r"\b((?:[a-z_]+\.)?[a-z_0-9]+) (?:=|<=|>=) ([-+]?[0-9][0-9.eE+-]*)", alt)
        sets = [f"{k if '.' in k else SECTION_OF[k] + '.' + k}={v.rstrip('.')}" for k, v in pairs]
        if sets:
            out.append(sets)
    return out


def follow(sets, depth=4, seen=()):
    """Apply every suggestion of the refusal of `sets`, recursively; returns the problems found: a message
    without a suggestion, or a suggestion that leads back to the same check."""
    msg = refusal(sets)
    if msg is None:
        return []
    check = re.sub(r"[-0-9.e+]+", "#", msg.split(";")[0].split(":")[0])  # the check, its numbers blanked
    alternatives = suggestions(msg)
    if not alternatives or depth == 0 or check in seen:
        return [f"{sets}: {msg}"]
    problems = []
    for alt in alternatives:
        problems += follow(sets + alt, depth - 1, seen + (check,))
    return problems


@pytest.mark.parametrize("sets", [
    ["box.lengths=[1.0, 0.17]", "sph.n_particles=425"],                 # suggested 400, 392, 384, then skin
    ["box.lengths=[1.0, 0.17]", "sph.n_particles=425", "sph.skin=0.004"],
    ["box.dim=3", "sph.n_particles=27"],                                 # "about -0.9 neighbours", cutoff > L/2
    ["box.dim=3", "box.lengths=[1, 1, 1]", "sph.n_particles=1000"],
    ["box.dim=3"],                                                       # 2500 is no cube
    ["box.dim=3", "box.lengths=[2.0, 1.0, 0.5]", "sph.n_particles=5000", "sph.cutoff=0.1"],
    ["sph.n_particles=2501"],
    ["sph.n_particles=1"],
    ["sph.n_particles=3"],
    ["sph.cutoff=0.04"],
    ["sph.cutoff=0.6"],
    ["sph.cutoff=0.5", "sph.n_particles=16"],
    ["sph.skin=0.45"],
    ["sph.min_neighbours=200"],
    ["sph.min_neighbours=5000"],
    ["box.lengths=[3.0, 0.5]", "sph.n_particles=1000"],
    ["box.lengths=[10.0, 0.3]", "sph.n_particles=777", "sph.cutoff=0.05", "sph.skin=0.005"],
    ["output.block_time=1e-9"],
])
def test_suggestions_are_accepted_by_the_checks(sets):
    assert follow(sets) == []
    msg = refused(sets)
    assert suggestions(msg), msg
    assert not re.search(r"about -\d", msg), msg  # no negative neighbour counts


def test_suggested_particle_counts_are_lattices_that_pass():
    msg = refused(["box.lengths=[1.0, 0.17]", "sph.n_particles=425", "sph.skin=0.004"])
    assert "does not fill" in msg and "use n_particles = 384 (a 48x8 lattice)" in msg, msg
    msg = refused(["box.dim=3", "sph.n_particles=27"])
    assert "sph.n_particles = 10648 (a 22x22x22 lattice)" in msg and "0.5705" not in msg, msg
    assert "about 0.0 neighbours" in msg, msg


# ---------------------------------------------------------------- 7. other values that would crash or are nonsense


@pytest.mark.parametrize("sets, needle", [
    (["output.flush_seconds=-1"], "output.flush_seconds"),
    (["output.steady_after=-1"], "output.steady_after"),
    (["run.progress_seconds=-1"], "run.progress_seconds"),
    (["sph.cfl=0"], "sph.cfl"),
    (["sph.cfl=-0.25"], "sph.cfl"),
    (["output.block_time=1e-9"], "output.block_time"),
    (["fluid.L0=1e300"], "fluid.L0"),
    (["fluid.L0=1e-300"], "fluid.L0"),
    (["polymer.lambda_H=1e-300"], "polymer.lambda_H"),
    (["fluid.rho0=5e-324"], "fluid.rho0"),
    (["polymer.bead_radius=5e-324"], "polymer.bead_radius"),
    (["fluid.input_units=reduced", "fluid.c_s=1e300"], "fluid.c_s"),
    (["fluid.input_units=reduced", "polymer.C2=1e300"], "polymer.C2"),
    (["fluid.input_units=reduced", "fluid.eta=1.7e308"], "fluid.eta"),
    (["energy.model=non_isothermal", "fluid.T0=1.7e308"], "fluid.T0"),
])
def test_nonsense_values_are_refused_naming_the_key(sets, needle):
    msg = refused(sets)
    assert needle in msg, msg


@pytest.mark.parametrize("sets", [
    ["output.timeseries_every=0"], ["output.snapshot_times=[0, 0.1, 1e6]"], ["output.steady_after=0"],
    ["output.flush_seconds=0"], ["run.progress_seconds=0"], ["output.block_time=0.02"],
    ["output.timeseries_every=100"], ["run.t_end=1e5"], ["polymer.dumbbells_per_particle=1000"],
    ["box.lengths=[1e3, 1e3]", "sph.n_particles=25000000", "sph.cutoff=8", "sph.skin=1"],
])
def test_unusual_but_valid_values_are_still_accepted(sets):
    assert refusal(sets) is None


def test_accepted_values_resolve_as_before():
    """The refactored checks derive the very same numbers (bitwise) for valid configurations."""
    d = config.resolve(config.load())
    assert d.neighbours == 2500 / 1.0 * (math.pi * 0.08 ** 2) - 1.0
    assert d.n_steps == int(round(40.0 / d.dt)) and d.timeseries_every == max(1, int(round(0.02 / d.dt)))
    assert d.lattice == (50, 50) and d.spacing == (0.02, 0.02)
