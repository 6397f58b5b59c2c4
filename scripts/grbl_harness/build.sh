#!/bin/sh
# Build the host harness around GRBL 1.1's unchanged planner.c (for scripts/grbl_time.py).
#   sh scripts/grbl_harness/build.sh GRBL_CHECKOUT [OUT_DIR]
# GRBL_CHECKOUT: a checkout of https://github.com/gnea/grbl.  The GRBL files are copied into
# OUT_DIR (default /tmp/grbl-harness), never into pnpcam; grbl.h here replaces GRBL's AVR one.
set -eu
src="$1/grbl"
out="${2:-/tmp/grbl-harness}"
here="$(cd "$(dirname "$0")" && pwd)"
mkdir -p "$out"
cp "$src/planner.c" "$src/planner.h" "$src/nuts_bolts.h" "$out/"
cp "$here/grbl.h" "$here/main.c" "$out/"
# the two helpers planner.c needs from nuts_bolts.c (the rest of that file needs the AVR)
{ echo '#include "grbl.h"'
  sed -n '/^float convert_delta_vector_to_unit_vector/,/^}/p;/^float limit_value_by_axis_maximum/,/^}/p' "$src/nuts_bolts.c"; } > "$out/nb_part.c"
gcc -O2 -I"$out" -o "$out/grblplan" "$out/main.c" "$out/nb_part.c" "$out/planner.c" -lm
echo "$out/grblplan"
