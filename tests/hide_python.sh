#!/bin/sh
# Run a command where no Python is reachable (tests/fmu/test_standalone.py): inside a mount namespace of its
# own (run this under `unshare -m`, as root), hide every Python installation, the virtual environments
# given as arguments and every libpython under empty tmpfs mounts (or /dev/null for a file), prove that
# no Python starts, then run the command.
#
#   unshare -m sh hide_python.sh VENV_PREFIX BASE_PREFIX -- COMMAND ARGS...
set -eu
mount --make-rprivate / 2>/dev/null || true
hide() {
    [ -e "$1" ] || return 0
    if [ -d "$1" ]; then mount -t tmpfs -o size=1m hidden "$1"; else mount --bind /dev/null "$1"; fi
}
while [ "$#" -gt 0 ] && [ "$1" != "--" ]; do hide "$1"; shift; done
[ "$#" -gt 0 ] && shift
for path in /usr/lib/python3* /usr/local/lib/python3* /root/.pyenv /usr/lib/x86_64-linux-gnu/libpython3* \
            /usr/local/lib/libpython3* $(ldconfig -p | awk '/libpython/ {print $NF}'); do
    hide "$path"
done
for python in python3 python /usr/bin/python3*; do
    if command -v "$python" >/dev/null 2>&1 && "$python" -c "import sys" >/dev/null 2>&1; then
        echo "hide_python: $python still starts" >&2
        exit 97
    fi
done
if ldconfig -p | awk '/libpython/ {print $NF}' | xargs -r cat 2>/dev/null | head -c 4 | grep -q ELF; then
    echo "hide_python: a libpython is still readable" >&2
    exit 98
fi
echo "hide_python: no Python starts here"
exec "$@"
