#!/usr/bin/env bash
# The README's test command. Makes .venv with the pinned Python packages the interop suites
# need (scripts/test-requirements.txt; once, then reused until the pins change), puts it first on
# PATH so the suites' `python3` is that one, and runs the workspace tests with the crash tests'
# fault hook. Extra arguments go to `cargo test`.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=${LODESTAR_TEST_VENV:-.venv}
pins=scripts/test-requirements.txt
stamp="$venv/.pins-$(sha256sum "$pins" | cut -c1-16)"
make_venv() {
    [ ! -e "$stamp" ] || return 0
    echo "== making $venv with the pinned test packages ($pins)"
    python3 -m venv "$venv" || { echo "python3 -m venv failed: install python3-venv (Debian) and retry"; exit 1; }
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$pins"
    touch "$stamp"
}
# --venv-only: make the venv and stop (CI makes it beside the test build). A build alone
# (`--no-run`) needs no Python.
case " $* " in
    " --venv-only ") make_venv; exit 0 ;;
    *" --no-run "*) ;;
    *) make_venv ;;
esac
[ ! -d "$venv" ] || PATH="$(cd "$venv" && pwd)/bin:$PATH"
export PATH
# fault-injection: the crash tests kill the binary mid-checkpoint through LODESTAR_FAULT.
exec cargo test --workspace --features lodestar-cli/fault-injection "$@"
