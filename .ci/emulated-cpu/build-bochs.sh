#!/usr/bin/env bash
# Builds the Bochs emulator that .ci/emulated-cpu/run-guest.sh boots: Bochs at commit 783b58fd6
# of github.com/bochs-emu/Bochs (master of 2026-08-22, LGPL; the 3.0 release's console stalled
# part-way through a run) with bochs-783b58fd6.patch (ours), which
#  - adds what a Linux guest needs to grant AMX: XFD (the IA32_XFD / IA32_XFD_ERR MSRs,
#    CPUID.(0Dh,1):EAX[4] and the tile-data component's XFD bit, #NM on a tile instruction
#    while XFD is armed);
#  - fixes four emulation bugs the engine's tests ran into: XSAVE of the tile configuration
#    (rows and bytes per row swapped: a context switch left the tiles unconfigured, #UD); XSAVE of
#    the tile data (reported "not in use" exactly when in use, so a context switch zeroed the
#    tiles, and only 8 of 16 rows saved); VDPBF16PS with a memory operand (declared a scalar
#    dword: a compressed EVEX displacement scaled by 4, not 64); VCVTNE2PS2BF16 (the upper half
#    converted from elements 16-31 of a 16-element register instead of 0-15);
#  - leaves LA57 (5-level paging) out of the Sapphire Rapids model.
# docs/EMULATED-CPUS.md.
#
#   .ci/emulated-cpu/build-bochs.sh BOCHS_CHECKOUT    # prints the path of the built binary
set -euo pipefail
src=$(cd "$1" && pwd)
patch=$(cd "$(dirname "$0")" && pwd)/bochs-783b58fd6.patch
cd "$src"
if ! grep -q "ia32_xfd_err" bochs/cpu/cpu.h; then
  patch -p1 < "$patch" >&2
fi
cd bochs
./configure --with-nogui --with-term=no --enable-x86-64 --enable-cpu-level=6 --enable-avx \
  --enable-evex --enable-amx --enable-all-optimizations --enable-cdrom --enable-pci \
  --disable-plugins --disable-docbook --disable-readline >&2
make -j"$(nproc)" >&2
echo "$PWD/bochs"
