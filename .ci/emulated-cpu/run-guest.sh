#!/usr/bin/env bash
# Runs the library's model tests, the README sample four ways (f32, bf16 on AMX, bf16 on
# AVX512-BF16 dot products, bf16 emulated) and the remaining library tests inside a Linux guest
# on an emulated CPU (Bochs), for the AVX-512, AVX512-BF16 and AMX code paths a development
# machine may lack. Not part of .ci/run: a run took 31 minutes on Skylake-X here.
# docs/EMULATED-CPUS.md says why, how and what it found.
#
#   .ci/emulated-cpu/run-guest.sh BOCHS MODEL OUT
#
# BOCHS: a Bochs binary built by .ci/emulated-cpu/build-bochs.sh. MODEL: a Bochs CPU model,
# sapphire_rapids (AVX-512, AVX512-BF16, AVX512-FP16, AMX) or corei7_skylake_x (AVX-512F/BW/DQ/VL
# only). OUT: a new folder; it receives serial.out (the guest's console), bochs.log and one
# estimate JSON per mode (f32.json, amx.json, avx512bf16.json, emu.json). Exit status 0 when both
# test runs passed and all four estimates were written.
# Needs (Debian): busybox-static isolinux syslinux-common genisoimage cpio, and apt-get download
# of linux-image-amd64 (the guest kernel, Debian 12's 6.1). TIMEOUT_S (default 3600) bounds the run.
set -euo pipefail
bochs=$(readlink -f "$1")
model=$2
out=$3
repo=$(cd "$(dirname "$0")/../.." && pwd)
timeout_s=${TIMEOUT_S:-3600}
mkdir -p "$out"
out=$(cd "$out" && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

cd "$repo"
cargo build --release --features cli >&2
unit=$(cargo test --release --lib --no-run --message-format=json 2>/dev/null |
  python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["kind"] == ["lib"]:
        print(m["executable"])')

# The guest kernel: Debian's (AMX support needs Linux >= 5.16 and XFD, which the patched Bochs has).
(cd "$work" &&
  deb=$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-/{print $2; exit}') &&
  apt-get download "$deb" >/dev/null 2>&1 && dpkg-deb -x "$deb"_*.deb kimg)
mkdir -p "$work/iso/isolinux"
cp "$work"/kimg/boot/vmlinuz-* "$work/iso/vmlinuz"

# initramfs: busybox, the two binaries, their shared libraries, and the files the tests read at
# the repository's absolute path (compiled in by env!("CARGO_MANIFEST_DIR")).
root="$work/root"
mkdir -p "$root"/{bin,proc,sys,dev,tmp,t} "$root$repo/conformance"
cp /bin/busybox "$root/bin/"
for a in sh mount poweroff cat echo sleep sync grep sort tr; do ln -s busybox "$root/bin/$a"; done
strip -o "$root/t/unit" "$unit"
strip -o "$root/t/cli" target/release/unipose9d
for lib in $(ldd "$root/t/unit" "$root/t/cli" | awk '/=>/{print $3} /^[ \t]*\// && !/:$/{print $1}' | sort -u); do
  mkdir -p "$root$(dirname "$lib")" && cp -L "$lib" "$root$lib"
done
cp -r samples "$root$repo/"
cp conformance/sampler_golden.json "$root$repo/conformance/"
cat > "$root/init" <<'EOF'
#!/bin/sh
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
echo "GUEST: up"
grep -o -w -E "avx512f|avx512_bf16|avx512_fp16|amx_tile|amx_bf16" /proc/cpuinfo | sort -u | tr '\n' ' '
echo
/t/run.sh
echo "GUEST: done"
sync
sleep 5
poweroff -f
EOF
cat > "$root/t/run.sh" <<EOF
#!/bin/sh
cd $repo
echo "GUEST: info"
/t/cli info 2>&1
echo "GUEST: model tests"
RUST_BACKTRACE=1 /t/unit --test-threads=1 model:: --skip kernels_run_on_an_emulated_avx2_only_cpu 2>&1
echo "GUEST: model rc=\$?"
for mode in f32 amx avx512bf16 emu; do
  case \$mode in
    f32) args="";;
    amx) args="--precision bf16";;
    avx512bf16) args="--precision bf16 --isa avx512-bf16";;
    emu) args="--precision bf16 --bf16 emulated";;
  esac
  echo "GUEST: estimate \$mode"
  /t/cli estimate --frame samples/synth/000000 --out /tmp/\$mode.json \$args 2>&1 | tail -2
  echo "GUEST: JSON-BEGIN \$mode"
  cat /tmp/\$mode.json
  echo
  echo "GUEST: JSON-END \$mode"
done
echo "GUEST: other tests"
RUST_BACKTRACE=1 /t/unit --test-threads=1 --skip model:: 2>&1
echo "GUEST: other rc=\$?"
EOF
chmod +x "$root/init" "$root/t/run.sh"
(cd "$root" && find . | cpio -o -H newc 2>/dev/null | gzip -1 > "$work/iso/initrd.gz")

cp /usr/lib/ISOLINUX/isolinux.bin /usr/lib/syslinux/modules/bios/ldlinux.c32 "$work/iso/isolinux/"
# clearcpuid=fsrm: on Bochs' models with fast short REP MOVSB (Icelake, Sapphire Rapids) this
# kernel jumps to a wrong address early in boot; without the feature it boots (not chased further).
cat > "$work/iso/isolinux/isolinux.cfg" <<'EOF'
DEFAULT linux
PROMPT 0
TIMEOUT 0
LABEL linux
  KERNEL /vmlinuz
  APPEND initrd=/initrd.gz console=ttyS0 loglevel=5 nokaslr mitigations=off clearcpuid=fsrm
EOF
genisoimage -quiet -o "$work/boot.iso" -b isolinux/isolinux.bin -c isolinux/boot.cat \
  -no-emul-boot -boot-load-size 4 -boot-info-table -J -R "$work/iso"

bios=$(dirname "$bochs")/bios
vga=
for f in "$bios"/VGABIOS-lgpl/VGABIOS-lgpl-latest.bin "$bios"/VGABIOS-lgpl-latest.bin; do
  if [ -z "$vga" ] && [ -f "$f" ]; then vga=$f; fi
done
# clock sync=none: guest time follows the instruction count, so the run is deterministic and the
# guest's timings are meaningless.
cat > "$work/bochsrc" <<EOF
memory: guest=1536, host=1536
cpu: model=$model, count=1, ips=400000000, reset_on_triple_fault=0
romimage: file=$bios/BIOS-bochs-latest
vgaromimage: file=$vga
ata0: enabled=1, ioaddr1=0x1f0, ioaddr2=0x3f0, irq=14
ata0-master: type=cdrom, path=$work/boot.iso, status=inserted
boot: cdrom
com1: enabled=1, mode=file, dev=$out/serial.out
display_library: nogui
log: $out/bochs.log
clock: sync=none, time0=local
pci: enabled=1, chipset=i440fx
panic: action=fatal
error: action=report
info: action=report
debug: action=ignore
EOF
rm -f "$out/serial.out"
timeout "$timeout_s" "$bochs" -q -f "$work/bochsrc" >"$out/bochs.stdout" 2>&1 || true

python3 - "$out" <<'EOF'
import json, re, sys
out = sys.argv[1]
try:
    text = open(f"{out}/serial.out", "rb").read().decode("utf-8", "replace")
except FileNotFoundError:
    sys.exit("no console output (the guest did not reach its init; see bochs.log)")
ok = True
for part in ("model", "other"):
    m = re.search(rf"GUEST: {part} rc=(\d+)", text)
    print(f"{part} tests: rc={m.group(1) if m else 'missing'}")
    ok &= bool(m) and m.group(1) == "0"
for mode in ("f32", "amx", "avx512bf16", "emu"):
    m = re.search(rf"GUEST: JSON-BEGIN {mode}\r?\n(.*?)\r?\nGUEST: JSON-END {mode}", text, re.S)
    try:
        # Kernel messages can interleave with the console output; drop them.
        body = re.sub(r"\[\s*\d+\.\d+\][^\n]*\n", "", m.group(1))
        doc = json.loads(body)
        json.dump(doc, open(f"{out}/{mode}.json", "w"), indent=1)
        print(f"estimate {mode}: {doc['kernels']}")
    except Exception as e:  # noqa: BLE001 - report and fail
        print(f"estimate {mode}: missing ({e.__class__.__name__})")
        ok = False
sys.exit(0 if ok else 1)
EOF
