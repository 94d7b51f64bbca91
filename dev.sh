#!/usr/bin/env bash
# One entry point that sets everything up, then runs fsi or the tests.
#   ./dev.sh run [fsi run options]   run the default case (the paper's tall building)
#   ./dev.sh test [pytest options]   run the test suite (installs a single-node Slurm for its executor tests)
#   ./dev.sh fsi ARGS...             any fsi command in the project's environment
# On a machine with nothing installed (Debian 12, as root) it installs FreeFEM
# from Debian's packages and the Python package into .venv.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="${FSI_VENV:-$here/.venv}"
python="${PYTHON:-python3}"

say() { printf '[dev.sh] %s\n' "$*" >&2; }

need_apt=()
command -v FreeFem++ >/dev/null 2>&1 || need_apt+=(freefem++)
dpkg -s libfreefem++ >/dev/null 2>&1 || need_apt+=(libfreefem++)
# an optimized BLAS under MUMPS: its dense kernels take a quarter off each fluid solve against the
# reference BLAS freefem++ pulls in (benchmarks/overhead.py). Single-threaded, so that `--jobs N`
# runs N solves on N cores without oversubscribing them; Debian's alternatives switch to it.
dpkg -s libopenblas0-serial >/dev/null 2>&1 || need_apt+=(libopenblas0-serial)
# fsi's own FreeFEM plugin (fsi_cli/plugins/fsi_mumps.cpp, MUMPS with the AMD ordering) is built
# below against FreeFEM's and MUMPS's headers: installed as root; without them (not root) fsi
# runs with MUMPS_seq, so they are no reason to stop
need_build=()
command -v g++ >/dev/null 2>&1 || need_build+=(g++)
dpkg -s libfreefem++-dev >/dev/null 2>&1 || need_build+=(libfreefem++-dev)
dpkg -s libmumps-headers-dev >/dev/null 2>&1 || need_build+=(libmumps-headers-dev)
if ((${#need_build[@]})); then
    if [[ $(id -u) -eq 0 ]]; then
        need_apt+=("${need_build[@]}")
    else
        say "not root: fsi's MUMPS plugin needs ${need_build[*]} (sudo apt-get install -y ${need_build[*]}); fsi uses MUMPS_seq"
    fi
fi
# gmsh's wheel (the 3D scenes' mesher, fsi_cli/mesh3d.py) links the GL and X libraries of its
# GUI even when it meshes headless: without them `import gmsh` fails. The 3D structure's picture
# is rendered by VTK on an EGL surface with Mesa's software renderer: no X server needed
for lib in libglu1-mesa libgl1 libgomp1 libxcursor1 libxft2 libxinerama1 libegl1 libegl-mesa0 libgl1-mesa-dri; do
    dpkg -s "$lib" >/dev/null 2>&1 || need_apt+=("$lib")
done
# the tests run `--executor slurm` on a single-node Slurm (.ci/slurm-single-node starts and stops it
# for the session; tests/test_executors.py fails, never skips, when it cannot)
if [[ "${1:-run}" == test ]]; then
    command -v slurmctld >/dev/null 2>&1 || need_apt+=(slurm-wlm)
    command -v munged >/dev/null 2>&1 || need_apt+=(munge)
fi
if ((${#need_apt[@]})); then
    if [[ $(id -u) -ne 0 ]]; then
        say "missing Debian packages: ${need_apt[*]}; run as root or: sudo apt-get install -y ${need_apt[*]}"
        exit 4
    fi
    say "installing ${need_apt[*]} from Debian's packages"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${need_apt[@]}" >/dev/null
fi

if [[ ! -x "$venv/bin/python" ]]; then
    say "creating the virtual environment $venv"
    "$python" -m venv "$venv"
    "$venv/bin/python" -m pip install -q --upgrade pip
fi
# what the install is made of: pyproject.toml and every file of the package and its data (names
# and contents). The same stamp as at the last install means the installed fsi is these sources,
# and pip (14 s even with nothing to do) is skipped.
install_stamp() {
    (cd "$here" && find pyproject.toml fsi_cli templates cases -type f ! -name '*.pyc' ! -path '*/__pycache__/*' \
        -print0 | LC_ALL=C sort -z | xargs -0 sha256sum) | sha256sum | cut -d' ' -f1
}
stamp_file="$venv/.fsi-install-stamp"
stamp="$(install_stamp)"
# -I: not from the source folder, which would hide a failed install
if [[ -f "$stamp_file" && "$(cat "$stamp_file")" == "$stamp" ]] && "$venv/bin/python" -I -c "import fsi_cli" 2>/dev/null; then
    say "fsi in $venv is current (its sources are unchanged since it was installed)"
else
    rm -f "$stamp_file"
    # a normal (not editable) install, so templates and cases come as package data
    say "installing fsi into $venv"
    if ! "$venv/bin/python" -m pip install -q "$here[test]" >"$venv/pip.log" 2>&1; then
        tail -n 15 "$venv/pip.log" >&2
        say "pip could not install fsi and its dependencies (whole log: $venv/pip.log)"
        exit 1
    fi
    "$venv/bin/python" -I -c "import fsi_cli" || { say "the fsi package did not install"; exit 1; }
    printf '%s\n' "$stamp" >"$stamp_file"
fi

# fsi's MUMPS plugin, into the folder of this installation fsi loads it from (freefem.fsi_plugin_dir:
# <venv>/lib/fsi/plugins), owned by whoever runs this and writable by no one else, as fsi requires of
# code it loads. Built again when its source changes; linked to the MUMPS library MUMPS_seq uses.
build_plugin() {
    local source="$here/fsi_cli/plugins/fsi_mumps.cpp" dest="$venv/lib/fsi/plugins"
    local want have="" mumps common
    want="$(sha256sum "$source" | cut -d' ' -f1)"
    [[ -f "$dest/fsi_mumps.sha256" ]] && have="$(cat "$dest/fsi_mumps.sha256")"
    if [[ -f "$dest/fsi_mumps.so" && "$want" == "$have" ]]; then
        return 0
    fi
    mumps="$(ldd "$plugin_dir/MUMPS_seq.so" 2>/dev/null | awk '$1 ~ /^libdmumps_seq/ {print $3}' || true)"
    common="$(ldd "$plugin_dir/MUMPS_seq.so" 2>/dev/null | awk '$1 ~ /^libmumps_common_seq/ {print $3}' || true)"
    if [[ -z "$mumps" || -z "$common" || ! -f /usr/include/freefem++/ff++.hpp || ! -f /usr/include/dmumps_c.h ]] \
        || ! command -v g++ >/dev/null 2>&1; then
        say "fsi's MUMPS plugin not built (needs g++, libfreefem++-dev, libmumps-headers-dev): fsi uses MUMPS_seq"
        return 0
    fi
    say "building fsi's MUMPS plugin into $dest"
    (umask 022 && mkdir -p "$dest")
    chmod go-w "$venv/lib/fsi" "$dest"
    # the defines of Debian's build of FreeFEM (ff-c++ -n): the layout of its headers follows them
    if ! g++ -w -O3 -shared -fPIC -std=c++14 -DBAMG_LONG_LONG -DNCHECKPTR -DNDEBUG \
        -I/usr/include/freefem++ -I/usr/include/mumps_seq -o "$dest/.fsi_mumps.so.tmp" "$source" \
        "$mumps" "$common" 2>"$venv/plugin-build.log"; then
        tail -n 15 "$venv/plugin-build.log" >&2
        rm -f "$dest/.fsi_mumps.so.tmp"
        say "fsi's MUMPS plugin did not compile (whole log: $venv/plugin-build.log)"
        exit 1
    fi
    chmod 755 "$dest/.fsi_mumps.so.tmp"
    mv -f "$dest/.fsi_mumps.so.tmp" "$dest/fsi_mumps.so"
    printf '%s\n' "$want" >"$dest/fsi_mumps.sha256"
}
plugin_dir="$("$venv/bin/python" -I -c "from fsi_cli import freefem; print(freefem.find_plugin_dir() or '')" || true)"
build_plugin

cmd="${1:-run}"
shift || true
case "$cmd" in
    run)  exec "$venv/bin/fsi" run "$@" ;;
    test) cd "$here" && exec "$venv/bin/pytest" "$@" ;;
    fsi)  exec "$venv/bin/fsi" "$@" ;;
    *)    say "unknown command '$cmd' (use: run, test, fsi)"; exit 2 ;;
esac
