#!/usr/bin/env bash
# Set up swmrctl in ./.venv on a fresh machine.
#   ./setup.sh        the tool (runtime dependencies)
#   ./setup.sh test   the tool, every optional backend and driver, and the test dependencies
set -euo pipefail
cd "$(dirname "$0")"
python3 -m venv .venv
py=.venv/bin/python
$py -m pip install -q --upgrade pip
case "${1:-}" in
  "") $py -m pip install -q -e . ;;
  test) $py -m pip install -q -e ".[test]" ;;
  *) echo "usage: ./setup.sh [test]" >&2; exit 2 ;;
esac
echo "swmrctl installed in .venv ($($py -c 'import swmrctl; print(swmrctl.__version__)'))"
