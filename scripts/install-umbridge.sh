#!/usr/bin/env bash
# Install the reference UM-Bridge Python package (umbridge 1.2.10, from PyPI) into a virtual
# environment, for the UM-Bridge tests (tests/umbridge_*.rs) and examples/umbridge/. Needs
# python3 with venv and the package registry. Idempotent. The environment is
# target/umbridge-venv (or $1); the tests look for its python there.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
venv="${1:-target/umbridge-venv}"
version="1.2.10"
if [ -x "$venv/bin/python" ] && "$venv/bin/python" -c "import umbridge, importlib.metadata as m; assert m.version('umbridge') == '$version'" 2>/dev/null; then
    echo "install-umbridge: umbridge $version already in $venv"
    exit 0
fi
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check "umbridge==$version"
"$venv/bin/python" -c "import umbridge, importlib.metadata as m; print('install-umbridge: umbridge', m.version('umbridge'), 'in $venv')"
