#!/usr/bin/env bash
# tools/setup.sh: create .venv in this checkout with everything parsph needs.
#
#   bash tools/setup.sh          (./run calls it on first use; safe to run again)
#
# Environment:
#   MPI_SETUP=auto|parallel|serial  auto (default): parallel when root and apt-get exist,
#                                   else serial.
#       parallel: Debian MPI + Debian parallel HDF5, h5py built from source with MPI
#                 (MPI-IO, driver='mpio'); the built wheels are cached.
#       serial:   pip-only: the PyPI mpich + mpi4py + h5py wheels; MPI works, h5py is
#                 serial (no MPI-IO).  No root needed.
#   MPI_FLAVOR=openmpi|mpich        Debian MPI for the parallel path (default openmpi:
#                                   Debian's MPICH busy-polls, so 3 ranks on 2 cores crawl).
#   PARSPH_CACHE_DIR                where built wheels are kept (default ~/.cache/parsph);
#                                   a second set-up on the same machine reuses them.
#   PARSPH_PYTHON                   interpreter for the venv (default python3.11, else python3).
#   H5PY_VERSION, MPI4PY_VERSION    versions to install (defaults below).
#   CI=true                         MPI-IO is required: the set-up fails without it.
#
# Why each step is done the way it is: docs/install.md (its sections are cited below).
set -Eeuo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)
cd "$ROOT"
VENV=$ROOT/.venv
VPY=$VENV/bin/python
STAMP=$VENV/.parsph-setup-ok
MODEFILE=$VENV/.parsph-mode
T0=$SECONDS

H5PY_VERSION=${H5PY_VERSION:-3.16.0}
MPI4PY_VERSION=${MPI4PY_VERSION:-4.1.2}
BASE_PACKAGES=(numpy numba pytest pytest-mpi pytest-timeout "pytest-xdist>=3.2" matplotlib vtk "setuptools>=77" wheel)
BUILD_PACKAGES=("cython>=3,<4" pkgconfig packaging)   # only when h5py is built here

NSTEPS=8
STEP=0
STEP_NAME="start"
HINT=""
BG_PIDS=()

say() { printf 'parsph setup: %s\n' "$*"; }
elapsed() { local s=$((SECONDS - T0)); printf '%dm%02ds' $((s / 60)) $((s % 60)); }
step() {
    STEP=$((STEP + 1)); STEP_NAME=$1; HINT=${2:-}
    say "step $STEP/$NSTEPS: $STEP_NAME  [$(elapsed)]"
}
fail_report() {
    say "FAILED at step $STEP/$NSTEPS ($STEP_NAME) after $(elapsed)"
    if [ -n "$HINT" ]; then say "try: $HINT"; fi
}
die() {
    say "ERROR: $*"
    fail_report
    exit 1
}
on_error() {
    local rc=$?
    # Subshells and command substitutions inherit the trap (set -E): report only once.
    if [ "$BASHPID" != "$$" ]; then exit "$rc"; fi
    trap - ERR
    say "a command failed with exit code $rc: ${BASH_COMMAND}"
    fail_report
    exit "$rc"
}
cleanup() {
    local p
    for p in "${BG_PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
}
trap on_error ERR
trap cleanup EXIT

# pip, without the warnings about configured find-links folders that do not exist.
pip() {
    { "$VPY" -m pip --disable-pip-version-check --no-input "$@" 2>&1 1>&3 |
        { grep -v "^WARNING: Location '.*' is ignored: it is neither a file nor a directory" >&2 || true; }
    } 3>&1
}

# with_heartbeat LABEL LOG CMD...: runs CMD with its output in LOG, printing a line every
# 30 s so that a long build does not look hung.
with_heartbeat() {
    local label=$1 log=$2; shift 2
    ( while sleep 30; do say "  ... $label still running [$(elapsed)]"; done ) &
    local hb=$! rc=0
    "$@" >"$log" 2>&1 || rc=$?
    kill "$hb" 2>/dev/null || true
    wait "$hb" 2>/dev/null || true
    return "$rc"
}

# Prints the last lines of a build log and fails.
log_fail() {
    say "last lines of $1:"
    tail -n 40 "$1" | sed 's/^/    | /'
    die "$2 (full log: $1)"
}

dpkg_installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q 'install ok installed'; }
sanitize() { printf '%s' "$1" | tr -c 'A-Za-z0-9._-' '_'; }

# ---------------------------------------------------------------------------------------
step "choose the mode and the interpreter" \
     "MPI_SETUP=serial bash tools/setup.sh for a pip-only set-up without MPI-IO"

rm -f "$STAMP"
MODE=${MPI_SETUP:-auto}
FLAVOR=${MPI_FLAVOR:-openmpi}
case $FLAVOR in openmpi|mpich) ;; *) die "MPI_FLAVOR must be openmpi or mpich, not '$FLAVOR'" ;; esac
IS_ROOT=0; [ "$(id -u)" = 0 ] && IS_ROOT=1
HAVE_APT=0; command -v apt-get >/dev/null 2>&1 && HAVE_APT=1
case $MODE in
    auto) if [ $IS_ROOT = 1 ] && [ $HAVE_APT = 1 ]; then MODE=parallel; else MODE=serial; fi ;;
    parallel|serial) ;;
    *) die "MPI_SETUP must be auto, parallel or serial, not '$MODE'" ;;
esac
CI_STRICT=0
case ${CI:-} in true|TRUE|True|1|yes) CI_STRICT=1 ;; esac
if [ $CI_STRICT = 1 ] && [ "$MODE" = serial ]; then
    HINT="run CI as root on a Debian machine (apt-get), or unset MPI_SETUP=serial"
    die "CI=true requires MPI-IO (parallel h5py), but the set-up mode is serial"
fi
if [ "$MODE" = serial ]; then VTAG=serial; DESC="mode serial"
else VTAG=parallel-$FLAVOR; DESC="mode parallel, flavour $FLAVOR"; fi

if [ -n "${PARSPH_PYTHON:-}" ]; then
    CANDIDATES=("$PARSPH_PYTHON")
else
    CANDIDATES=(python3.11 python3.12 python3.13 python3)
fi
PY=""
for c in "${CANDIDATES[@]}"; do
    if command -v "$c" >/dev/null 2>&1 &&
       "$c" -c 'import sys; sys.exit(sys.version_info < (3, 11))' >/dev/null 2>&1; then
        PY=$("$c" -c 'import sys; print(sys.executable)')
        break
    fi
done
[ -n "$PY" ] || die "no Python >= 3.11 found (tried: ${CANDIDATES[*]}); set PARSPH_PYTHON=/path/to/python3.11"
PYTAG=$("$PY" -c 'import sys, platform; print(f"cp{sys.version_info[0]}{sys.version_info[1]}-{platform.machine()}")')
say "$DESC, python $PY ($PYTAG)"

WHEELS=${PARSPH_CACHE_DIR:-${HOME:-/root}/.cache/parsph}/wheels
if ! mkdir -p "$WHEELS" 2>/dev/null || [ ! -w "$WHEELS" ]; then
    say "warning: wheel cache $WHEELS is not writable; building without a cache"
    WHEELS=$(mktemp -d)
fi

# ---------------------------------------------------------------------------------------
step "system packages" \
     "check that apt-get works (apt-get update), or use MPI_SETUP=serial"

SYS_PKGS=()
if [ "$MODE" = parallel ]; then
    SYS_PKGS+=("libhdf5-$FLAVOR-dev" pkg-config)
    if [ "$FLAVOR" = openmpi ]; then SYS_PKGS+=(openmpi-bin libopenmpi-dev); else SYS_PKGS+=(mpich libmpich-dev); fi
    command -v gcc >/dev/null 2>&1 || SYS_PKGS+=(gcc libc6-dev)
    # Debian's python3 needs its headers for the source builds (docs/install.md#the-steps).
    if ! "$PY" -c 'import os, sys, sysconfig
sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))'; then
        case $PY in /usr/*) SYS_PKGS+=(python3-dev) ;;
                    *) die "$PY has no Python.h, which the h5py build needs" ;; esac
    fi
fi
if ! "$PY" -c 'import venv, ensurepip' >/dev/null 2>&1; then
    case $PY in /usr/*) SYS_PKGS+=(python3-venv) ;;
                *) die "$PY cannot create a venv (no venv/ensurepip module)" ;; esac
fi
MISSING=()
if [ ${#SYS_PKGS[@]} -gt 0 ]; then
    for p in "${SYS_PKGS[@]}"; do dpkg_installed "$p" || MISSING+=("$p"); done
fi
if [ ${#MISSING[@]} -eq 0 ]; then
    if [ ${#SYS_PKGS[@]} -gt 0 ]; then say "already installed: ${SYS_PKGS[*]}"; else say "none needed"; fi
else
    [ $IS_ROOT = 1 ] && [ $HAVE_APT = 1 ] ||
        die "missing Debian packages ${MISSING[*]}, and apt-get needs root here"
    say "apt-get install ${MISSING[*]}"
    export DEBIAN_FRONTEND=noninteractive
    APT=(apt-get -o DPkg::Lock::Timeout=600 -o Acquire::Retries=3)
    t=$SECONDS
    "${APT[@]}" update -qq
    "${APT[@]}" install -y -qq --no-install-recommends "${MISSING[@]}" >/dev/null
    say "apt done in $((SECONDS - t)) s"
fi
if [ "$MODE" = parallel ]; then
    # Name every tool by flavour: plain mpicc/mpiexec/hdf5.pc are Debian alternatives
    # that may point at the other MPI (docs/install.md#modes-and-mpi-flavours).
    MPICC=/usr/bin/mpicc.$FLAVOR
    MPIEXEC=/usr/bin/mpiexec.$FLAVOR
    [ -x "$MPICC" ] || die "$MPICC is missing"
    [ -x "$MPIEXEC" ] || die "$MPIEXEC is missing"
    pkg-config --exists "hdf5-$FLAVOR" || die "pkg-config does not know hdf5-$FLAVOR"
    HDF5_PKG_VERSION=$(dpkg-query -W -f='${Version}' "libhdf5-$FLAVOR-dev")
    if [ "$FLAVOR" = openmpi ]; then MPI_PKG=libopenmpi-dev; else MPI_PKG=libmpich-dev; fi
    MPI_PKG_VERSION=$(dpkg-query -W -f='${Version}' "$MPI_PKG")
    say "hdf5-$FLAVOR $(pkg-config --modversion "hdf5-$FLAVOR") (deb $HDF5_PKG_VERSION), $MPI_PKG $MPI_PKG_VERSION"
fi

# ---------------------------------------------------------------------------------------
step "virtual environment .venv" "rm -rf .venv and run ./run setup again"

if [ -e "$VENV" ]; then
    reason=""
    if [ ! -f "$MODEFILE" ]; then
        reason="it was not completed by tools/setup.sh"
    elif [ "$(cat "$MODEFILE")" != "$VTAG" ]; then
        reason="it was made for '$(cat "$MODEFILE")', now '$VTAG'"
    elif ! "$VPY" -c 'import sys' >/dev/null 2>&1; then
        reason="its python does not start"
    elif [ "$("$VPY" -c 'import sys, platform; print(f"cp{sys.version_info[0]}{sys.version_info[1]}-{platform.machine()}")')" != "$PYTAG" ]; then
        reason="it uses another Python version"
    else
        case $(head -n 1 "$VENV/bin/pip" 2>/dev/null) in
            "#!$VENV/bin/python"*) ;;
            *) reason="it was made in another folder" ;;
        esac
    fi
    if [ -n "$reason" ]; then
        say "removing the old .venv: $reason"
        rm -rf "$VENV"
    fi
fi
if [ ! -e "$VENV" ]; then
    "$PY" -m venv "$VENV"
    pip install -q --upgrade pip
    echo "$VTAG" > "$MODEFILE"
    say "created .venv with $("$VPY" -m pip --version | cut -d' ' -f1-2)"
else
    say "reusing .venv ($VTAG)"
fi

# ---------------------------------------------------------------------------------------
step "python packages (${BASE_PACKAGES[*]})" \
     "check that PyPI is reachable: $VPY -m pip download --no-deps -d /tmp/x pytest"

# Never upgrade: a resolver must not touch a built mpi4py/h5py
# (docs/install.md#never-let-pip-replace-the-built-packages).
pip install -q "${BASE_PACKAGES[@]}"
say "$("$VPY" -c 'import numpy, numba, pytest; print(f"numpy {numpy.__version__}, numba {numba.__version__}, pytest {pytest.__version__}")')"

# ---------------------------------------------------------------------------------------
mpi4py_links() {   # true when the installed mpi4py's MPI module links library $1
    local so
    so=$("$VPY" -c 'import glob, os, importlib.util as u
s = u.find_spec("mpi4py"); d = os.path.dirname(s.origin) if s else ""
print(next(iter(sorted(glob.glob(os.path.join(d, "MPI*.so")))), ""))' 2>/dev/null) || return 1
    [ -n "$so" ] && ldd "$so" 2>/dev/null | grep -q "$1"
}
mpi4py_version() { "$VPY" -c 'import importlib.metadata as m; print(m.version("mpi4py"))' 2>/dev/null || true; }

step "mpi4py $MPI4PY_VERSION" \
     "rm -rf $WHEELS/mpi4py-* and run ./run setup again"

MPI4PY_BG=""
if [ "$MODE" = serial ]; then
    pip install -q --only-binary=:all: mpich "mpi4py==$MPI4PY_VERSION"
    say "pip mpich $("$VPY" -c 'import importlib.metadata as m; print(m.version("mpich"))') + mpi4py wheel"
elif [ "$FLAVOR" = openmpi ]; then
    # The PyPI wheel loads Debian's libmpi.so.40 (docs/install.md#mpi4py).
    if [ "$(mpi4py_version)" != "$MPI4PY_VERSION" ]; then
        pip install -q --no-deps --only-binary=mpi4py "mpi4py==$MPI4PY_VERSION"
    fi
    say "mpi4py $(mpi4py_version) (PyPI wheel, runs on Debian Open MPI)"
else
    # Debian MPICH needs mpi4py built from source (docs/install.md#mpi4py).
    MPI4PY_KEY=$WHEELS/mpi4py-$MPI4PY_VERSION-mpich_$(sanitize "$MPI_PKG_VERSION")-$PYTAG
    if [ "$(mpi4py_version)" = "$MPI4PY_VERSION" ] && mpi4py_links libmpich.so; then
        say "mpi4py $MPI4PY_VERSION built for Debian MPICH is already installed"
    else
        cached=$(ls "$MPI4PY_KEY"/mpi4py-*.whl 2>/dev/null | head -n 1 || true)
        if [ -n "$cached" ]; then
            pip install -q --no-deps --force-reinstall "$cached"
            if mpi4py_links libmpich.so; then
                say "mpi4py from the cache: $cached"
            else
                say "cached $cached does not link libmpich: removing it"
                rm -rf "$MPI4PY_KEY"; cached=""
            fi
        fi
        if [ -z "$cached" ]; then
            # h5py's build only needs mpi4py's headers: give it the wheel now and build the
            # real one alongside the h5py build.
            pip install -q --no-deps --only-binary=mpi4py "mpi4py==$MPI4PY_VERSION"
            MPI4PY_LOG=$VENV/build-mpi4py.log
            MPI4PY_TMP=$(mktemp -d "$WHEELS/.mpi4py-build.XXXXXX")
            say "building mpi4py from source with MPICC=$MPICC in the background (log $MPI4PY_LOG)"
            ( MPICC=$MPICC "$VPY" -m pip --disable-pip-version-check --no-input wheel -q --no-deps \
                  --no-cache-dir --no-binary=mpi4py -w "$MPI4PY_TMP" "mpi4py==$MPI4PY_VERSION" ) \
                >"$MPI4PY_LOG" 2>&1 &
            MPI4PY_BG=$!
            BG_PIDS+=("$MPI4PY_BG")
        fi
    fi
fi

# ---------------------------------------------------------------------------------------
h5py_ok() {   # installed h5py is $H5PY_VERSION and, on the parallel path, has MPI
    "$VPY" -c 'import sys, h5py
want, mode = sys.argv[1:3]
ok = h5py.__version__ == want and (mode == "serial" or h5py.get_config().mpi)
sys.exit(0 if ok else 1)' "$H5PY_VERSION" "$MODE" >/dev/null 2>&1
}

step "h5py $H5PY_VERSION" \
     "rm -rf $WHEELS/h5py-* and run ./run setup again; build log: .venv/build-h5py.log"

if [ "$MODE" = serial ]; then
    h5py_ok || pip install -q --only-binary=:all: "h5py==$H5PY_VERSION"
    say "h5py $H5PY_VERSION wheel (serial HDF5: no MPI-IO)"
elif h5py_ok; then
    say "h5py $H5PY_VERSION with MPI is already installed"
else
    H5PY_KEY=$WHEELS/h5py-$H5PY_VERSION-$FLAVOR-hdf5_$(sanitize "$HDF5_PKG_VERSION")-$PYTAG
    mkdir -p "$H5PY_KEY"
    # One build at a time per key: a second set-up waits, then takes the cached wheel.
    if command -v flock >/dev/null 2>&1; then
        exec 9>"$H5PY_KEY/.lock"
        flock -w 1800 9 || say "warning: could not lock $H5PY_KEY; going on"
    fi
    cached=$(ls "$H5PY_KEY"/h5py-*.whl 2>/dev/null | head -n 1 || true)
    if [ -n "$cached" ]; then
        pip install -q --no-deps --force-reinstall "$cached"
        if h5py_ok; then
            say "h5py from the cache: $cached"
        else
            say "cached $cached does not import with MPI: removing it and rebuilding"
            rm -f "$cached"; cached=""
        fi
    fi
    if [ -z "$cached" ]; then
        pip install -q "${BUILD_PACKAGES[@]}"
        H5PY_LOG=$VENV/build-h5py.log
        H5PY_TMP=$(mktemp -d "$H5PY_KEY/.build.XXXXXX")
        say "building h5py $H5PY_VERSION from source against hdf5-$FLAVOR (about 4 min on 2 cores; log $H5PY_LOG)"
        # Never with build isolation, never from pip's cache (docs/install.md#parallel-h5py).
        if ! with_heartbeat "h5py build" "$H5PY_LOG" env -u HDF5_DIR -u HDF5_INCLUDEDIR -u HDF5_LIBDIR \
                HDF5_MPI=ON CC="$MPICC" HDF5_PKGCONFIG_NAME="hdf5-$FLAVOR" \
                "$VPY" -m pip --disable-pip-version-check --no-input wheel --no-deps \
                --no-build-isolation --no-cache-dir --no-binary=h5py -w "$H5PY_TMP" \
                "h5py==$H5PY_VERSION"; then
            rm -rf "$H5PY_TMP"
            log_fail "$H5PY_LOG" "the h5py build failed"
        fi
        built=$(ls "$H5PY_TMP"/h5py-*.whl | head -n 1)
        mv "$built" "$H5PY_KEY/"
        rm -rf "$H5PY_TMP"
        cached=$H5PY_KEY/$(basename "$built")
        pip install -q --no-deps --force-reinstall "$cached"
        h5py_ok || die "the freshly built h5py does not import with MPI support"
        say "built and cached $cached"
    fi
    if command -v flock >/dev/null 2>&1; then exec 9>&-; fi
fi

if [ -n "$MPI4PY_BG" ]; then
    say "waiting for the mpi4py build"
    if ! with_heartbeat "mpi4py build" /dev/null wait "$MPI4PY_BG"; then
        rm -rf "$MPI4PY_TMP"
        log_fail "$MPI4PY_LOG" "the mpi4py build failed"
    fi
    BG_PIDS=()
    built=$(ls "$MPI4PY_TMP"/mpi4py-*.whl | head -n 1)
    mkdir -p "$MPI4PY_KEY"
    mv "$built" "$MPI4PY_KEY/"
    rm -rf "$MPI4PY_TMP"
    pip install -q --no-deps --force-reinstall "$MPI4PY_KEY/$(basename "$built")"
    mpi4py_links libmpich.so || die "the built mpi4py does not link Debian's libmpich"
    say "built and cached $MPI4PY_KEY/$(basename "$built")"
fi

# ---------------------------------------------------------------------------------------
step "parsph (editable) and .venv/bin/mpiexec" \
     "$VPY -m pip install --no-deps --no-build-isolation -e . shows the error"

project_ok() {
    [ -x "$VENV/bin/parsph" ] && "$VPY" -c 'import importlib.util, os, sys
s = importlib.util.find_spec("parsph")
locs = list(s.submodule_search_locations or []) if s else []
sys.exit(0 if locs and os.path.realpath(locs[0]) == os.path.realpath(sys.argv[1]) else 1)' \
        "$ROOT/parsph" >/dev/null 2>&1
}
if project_ok; then
    say "parsph is already installed in editable mode from $ROOT"
else
    # --no-deps: the resolver must not replace the built h5py/mpi4py
    # (docs/install.md#never-let-pip-replace-the-built-packages).
    # Its output (setuptools' warnings) goes to a log, shown when it fails.
    pip install -q --no-deps --no-build-isolation -e "$ROOT" >"$VENV/install-parsph.log" 2>&1 ||
        log_fail "$VENV/install-parsph.log" "the editable install of parsph failed"
    project_ok || die "parsph does not import from $ROOT/parsph after the editable install"
    say "installed parsph in editable mode"
fi

if [ "$MODE" = parallel ]; then
    # A script, not a symlink: MPICH's hydra looks for its proxy next to argv[0]. This and
    # the Open MPI settings (root, oversubscription): docs/install.md#the-mpi-launcher.
    tmp=$(mktemp "$VENV/bin/.mpiexec.XXXXXX")
    {
        echo '#!/bin/sh'
        echo "# Written by tools/setup.sh ($VTAG): launches the MPI that this venv's"
        echo "# mpi4py and h5py use. Always launch parsph and its tests with this file."
        if [ "$FLAVOR" = openmpi ]; then
            echo 'if [ "$(id -u)" = 0 ]; then'
            echo '    export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1'
            echo 'fi'
            echo 'export OMPI_MCA_rmaps_base_oversubscribe="${OMPI_MCA_rmaps_base_oversubscribe:-1}"'
            echo 'export MPI4PY_LIBMPI="${MPI4PY_LIBMPI:-libmpi.so.40}"'
            # SIGTERM (what schedulers send) must reach the ranks as a stop-and-checkpoint: Open MPI's
            # mpiexec kills the ranks on SIGTERM and exits 1, but forwards SIGUSR1 and returns the
            # ranks' exit code (3). So the launcher runs in the background and SIGTERM becomes SIGUSR1
            # (docs/reliability.md); SIGUSR1 itself (Slurm's early warning, --signal) is handed on, not left
            # to end this shell; stdin is handed on through fd 3 (a background job's is /dev/null).
            echo 'exec 3<&0'
            echo "$MPIEXEC \"\$@\" <&3 3<&- &"
            echo 'pid=$!'
            echo 'exec 3<&-'
            echo "trap 'kill -USR1 \$pid 2>/dev/null' TERM USR1"
            echo "trap 'kill -INT \$pid 2>/dev/null' INT"
            echo 'while :; do'
            echo '    wait $pid; rc=$?'
            echo '    kill -0 $pid 2>/dev/null || break  # wait returns early when a trapped signal arrives'
            echo 'done'
            echo 'exit $rc'
        else
            echo "exec $MPIEXEC \"\$@\""
        fi
    } > "$tmp"
    chmod 755 "$tmp"
    rm -f "$VENV/bin/mpiexec"
    mv "$tmp" "$VENV/bin/mpiexec"
    say ".venv/bin/mpiexec -> $MPIEXEC (wrapper script)"
else
    [ -x "$VENV/bin/mpiexec" ] || die ".venv/bin/mpiexec from the pip mpich wheel is missing"
    say ".venv/bin/mpiexec is the pip mpich wheel's"
fi

# ---------------------------------------------------------------------------------------
step "2-rank self-check" \
     "timeout 120 .venv/bin/mpiexec -n 2 .venv/bin/python -c 'from mpi4py import MPI; print(MPI.COMM_WORLD.size)' should print 2 twice"

SELFCHECK='
import os, shutil, sys, tempfile
from mpi4py import MPI
import h5py, numba, numpy
mode, flavor, require_mpiio = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
comm = MPI.COMM_WORLD
rank, size = comm.Get_rank(), comm.Get_size()
assert size == 2, (f"rank {rank}: COMM_WORLD has {size} rank(s), not 2: mpi4py does not use "
                   f"the MPI that .venv/bin/mpiexec launches (docs/install.md#mpi4py)")
vendor = MPI.get_vendor()[0]
want = {"openmpi": "Open MPI", "mpich": "MPICH"}[flavor] if mode == "parallel" else "MPICH"
assert vendor == want, f"mpi4py runs on {vendor}, expected {want}"
assert comm.allreduce(rank + 1) == 3
lib = MPI.Get_library_version().replace("\0", "").strip().splitlines()[0].strip()
mpi = h5py.get_config().mpi
if require_mpiio and not mpi:
    raise SystemExit("CI=true requires MPI-IO, but h5py.get_config().mpi is False")
io = "no MPI-IO"
if mpi:
    d = comm.bcast(tempfile.mkdtemp(prefix="parsph-selfcheck-") if rank == 0 else None)
    fn = os.path.join(d, "check.h5")
    with h5py.File(fn, "w", driver="mpio", comm=comm) as f:
        ds = f.create_dataset("x", (4,), dtype="i8")
        with ds.collective:
            ds[2 * rank:2 * rank + 2] = [10 * rank, 10 * rank + 1]
    with h5py.File(fn, "r", driver="mpio", comm=comm) as f:
        got = f["x"][:].tolist()
    assert got == [0, 1, 10, 11], got
    comm.Barrier()
    if rank == 0:
        shutil.rmtree(d)
    io = "MPI-IO write+read OK"
if rank == 0:
    print(f"parsph setup: self-check OK: {size} ranks, {lib} | h5py {h5py.__version__} "
          f"mpi = {mpi} ({io}) | numpy {numpy.__version__}, numba {numba.__version__}", flush=True)
'
timeout -k 10 120 "$VENV/bin/mpiexec" -n 2 "$VPY" -c "$SELFCHECK" "$MODE" "$FLAVOR" "$CI_STRICT" </dev/null
H5PY_MPI=$("$VPY" -c 'import h5py; print(h5py.get_config().mpi)')

{
    echo "mode=$MODE"
    if [ "$MODE" = parallel ]; then echo "flavor=$FLAVOR"; else echo "flavor=pip-mpich"; fi
    echo "python=$PYTAG"
    echo "h5py=$H5PY_VERSION mpi=$H5PY_MPI"
    echo "mpi4py=$MPI4PY_VERSION"
    echo "root=$ROOT"
    echo "inputs=$(cat tools/setup.sh pyproject.toml | sha256sum | cut -d' ' -f1)"
    echo "date=$(date -u +%Y-%m-%dT%H:%M:%SZ)"
} > "$STAMP"
STEP_NAME="done"
say "done in $(elapsed): $DESC, h5py mpi = $H5PY_MPI"
