#!/bin/sh
# Build the host harness around Marlin 2's unchanged src/module/planner.cpp (for
# scripts/marlin_time.py).
#   sh scripts/marlin_harness/build.sh MARLIN_CHECKOUT [OUT_DIR]
# MARLIN_CHECKOUT: a checkout of https://github.com/MarlinFirmware/Marlin (2.1.x; used with
# bugfix-2.1.x at 3c929ab18: later versions may rename what main.cpp calls).  Its Marlin/src
# and its default Configuration.h / Configuration_adv.h are copied into OUT_DIR (default
# /tmp/marlin-harness), never into pnpcam; the one change to the configuration is the board,
# BOARD_LINUX_RAMPS, whose HAL (src/HAL/LINUX) compiles on the host.  Every motion setting the
# harness needs (steps/mm, M203, M201, M204 T, M205 B/J) is set at run time from its arguments.
set -eu
src="$1/Marlin"
out="${2:-/tmp/marlin-harness}"
here="$(cd "$(dirname "$0")" && pwd)"
rm -rf "$out/Marlin"
mkdir -p "$out/Marlin"
cp -r "$src/src" "$out/Marlin/"
cp "$src/Configuration.h" "$src/Configuration_adv.h" "$out/Marlin/"
sed -i 's/^\([[:space:]]*#define MOTHERBOARD\) .*/\1 BOARD_LINUX_RAMPS/' "$out/Marlin/Configuration.h"
grep -q 'define MOTHERBOARD BOARD_LINUX_RAMPS' "$out/Marlin/Configuration.h"
flags="-std=gnu++17 -O2 -D__PLAT_LINUX__ -D__MARLIN_FIRMWARE__ -Wno-expansion-to-defined -I$out/Marlin/src -I$out/Marlin/src/HAL/LINUX/include"
# shellcheck disable=SC2086
g++ $flags -o "$out/marlinplan" "$here/main.cpp" "$out/Marlin/src/module/planner.cpp" -lm
echo "$out/marlinplan"
