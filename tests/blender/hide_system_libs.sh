#!/usr/bin/env bash
# Runs a command with the system's copies of the libraries a wheel bundles hidden from the dynamic loader,
# as on a machine without Debian's OpenVDB 10 (and the TBB, blosc, Imath, boost, log4cplus and compression
# libraries it pulls):
#
#     unshare --mount -- tests/blender/hide_system_libs.sh WHEEL COMMAND...
#
# It must run in a mount namespace of its own (it refuses to run in the machine's): for every library in
# WHEEL's `viscomelt.libs/` (auditwheel names them `<file name>-<8 hex digits>...`), it finds the system
# file of that name through the loader cache (`ldconfig -p`) and bind-mounts an empty file over it, so
# that loading it fails ("file too short"). No file is renamed or deleted; the mounts end with the
# namespace. The command gets the hidden paths in VISCOMELT_HIDDEN_LIBS (':'-separated) to check them.
set -euo pipefail
if [ "$#" -lt 2 ]; then
    echo "usage: unshare --mount -- $0 WHEEL COMMAND..." >&2
    exit 2
fi
wheel=$1
shift
if [ "$(readlink /proc/self/ns/mnt)" = "$(readlink /proc/1/ns/mnt)" ]; then
    echo "$0: refusing to hide libraries in the machine's own mount namespace; run it under unshare --mount" >&2
    exit 2
fi

# The bundled libraries' original file names: auditwheel inserts -<hash> before the first '.' of the name.
mapfile -t bundled < <(python3 - "$wheel" <<'EOF'
import re
import sys
import zipfile

for name in zipfile.ZipFile(sys.argv[1]).namelist():
    if name.startswith("viscomelt.libs/") and not name.endswith("/"):
        print(re.sub(r"-[0-9a-f]{8}(?=\.)", "", name.split("/", 1)[1], count=1))
EOF
)
if [ "${#bundled[@]}" -eq 0 ]; then
    echo "$0: $wheel bundles no libraries (viscomelt.libs/ is empty or missing): is it the repaired wheel?" >&2
    exit 1
fi

# Every system path the loader would find a bundled library at, by its real file name.
declare -A wanted=()
for name in "${bundled[@]}"; do wanted[$name]=1; done
declare -A hidden=()
while read -r path; do
    real=$(realpath -e "$path" 2>/dev/null) || continue
    [ -n "${wanted[$(basename "$real")]:-}" ] && hidden[$real]=1
done < <(ldconfig -p | sed -n 's/.* => //p')
for name in "${bundled[@]}"; do
    if ! printf '%s\n' "${!hidden[@]}" | grep -q "/$name\$"; then
        echo "$0: no system copy of $name found through ldconfig -p: nothing to hide for it" >&2
        exit 1
    fi
done

empty=$(mktemp)
for path in "${!hidden[@]}"; do
    mount --bind "$empty" "$path"
done
rm "$empty"  # the mounts keep the empty inode
echo "$0: hid ${#hidden[@]} system libraries: $(printf '%s ' "${!hidden[@]}" | xargs -n1 basename | sort | tr '\n' ' ')" >&2
VISCOMELT_HIDDEN_LIBS=$(printf '%s\n' "${!hidden[@]}" | sort | paste -sd:) exec "$@"
