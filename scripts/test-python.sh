#!/usr/bin/env bash
# The Python module's tests (part of scripts/run-tests.sh): a fresh venv in build/pyvenv, `pip install .`
# of this clone (scikit-build-core from PyPI, then python/CMakeLists.txt), pytest python/tests.
# By default the module links the library of ./build (run-tests.sh has just built and tested it),
# installed into build/pyprefix: pip, scikit-build-core, the module's compile and the wheel are what a
# user's `pip install .` runs, only the library is not compiled a second time. PSMNET_PYTHON_FULL=1
# (or no ./build) runs the plain `pip install .` instead. PSMNET_PYTHON picks the interpreter.
set -euo pipefail
cd "$(dirname "$0")/.."
python=${PSMNET_PYTHON:-$(command -v /usr/bin/python3 || command -v python3)}
venv=build/pyvenv
rm -rf "$venv"
"$python" -m venv "$venv"
"$venv/bin/python" -m pip install -q "numpy==1.26.4" "pytest==8.3.4"
if [ "${PSMNET_PYTHON_FULL:-0}" = 1 ] || [ ! -f build/CMakeCache.txt ]; then
  "$venv/bin/python" -m pip install -q .
else
  rm -rf build/pyprefix
  cmake --install build --prefix build/pyprefix >/dev/null
  "$venv/bin/python" -m pip install -q . --config-settings=cmake.define.PSMNET_PYTHON_PREBUILT="$PWD/build/pyprefix"
fi
# From the tests' folder, so `import psmnet_cl` can only find the installed module.
rc=0
(cd python/tests && "../../$venv/bin/python" -m pytest -q -p no:cacheprovider .) || rc=$?
if [ "$rc" -eq 5 ]; then echo "pytest collected no tests" >&2; exit 1; fi
exit "$rc"
