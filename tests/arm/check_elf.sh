#!/usr/bin/env bash
# Checks the Cortex-M3 firmware image: no heap, exception or double-precision code; flash/RAM within budget.
set -euo pipefail

# 48 KB of the 64 KB (the journal has the rest); the bootloader's test passes its 8 KB
FLASH_BUDGET=${FLASH_BUDGET:-49152}
RAM_BUDGET=${RAM_BUDGET:-12288}     # 12 KB of the 20 KB, stack reservation included
NM=${ARM_NM:-arm-none-eabi-nm}
READELF=${ARM_READELF:-arm-none-eabi-readelf}

fail() { echo "check_elf: FAIL: $*" >&2; exit 1; }

elf=${1:-}
[[ -n "$elf" ]] || fail "usage: $0 <path-to-elf> (no path given: was the arm build (FEEDER_CROSS) configured?)"
[[ -f "$elf" ]] || fail "ELF not found: $elf (build the firmware_arm target first)"
command -v "$NM" >/dev/null || fail "$NM not found"
command -v "$READELF" >/dev/null || fail "$READELF not found"
"$READELF" -h "$elf" 2>/dev/null | grep -q 'Machine:.*ARM' || fail "$elf is not an ARM ELF"

# Section table, allocated sections only: "name type addr size" (hex). The "[ n]" prefix is
# stripped first because its width varies.
sections=$("$READELF" -SW "$elf" | sed -n 's/^ *\[ *[0-9]*\] *//p' |
           awk '$1 ~ /^\./ && $7 ~ /A/ { print $1, $2, $3, $5 }')

# Flash = every allocated section with contents (code, constants, init_array and the load
# image of .data): Berkeley text + data. RAM = everything placed in SRAM (0x2000_0000 ..):
# .data + .bss + the .stack reservation.
flash_bytes=0 ram_bytes=0 stack_bytes=0
while read -r name type addr size; do
  addr=$((16#$addr)) size=$((16#$size))
  if [[ "$type" != NOBITS ]]; then flash_bytes=$((flash_bytes + size)); fi
  if (( addr >= 0x20000000 && addr < 0x40000000 )); then ram_bytes=$((ram_bytes + size)); fi
  if [[ "$name" == .stack ]]; then stack_bytes=$((stack_bytes + size)); fi
done <<<"$sections"

if (( stack_bytes == 0 )); then
  # No .stack section: fall back to the linker symbols, else RAM would silently omit the stack.
  sstack=$("$NM" "$elf" | awk '$3 == "_sstack" { print $1 }')
  estack=$("$NM" "$elf" | awk '$3 == "_estack" { print $1 }')
  [[ -n "$sstack" && -n "$estack" ]] ||
    fail "no stack reservation found (neither a .stack section nor _sstack/_estack)"
  stack_bytes=$(( 0x$estack - 0x$sstack ))
  ram_bytes=$(( ram_bytes + stack_bytes ))
fi

# Forbidden symbols. Weak undefined ones (w/v) are references that resolved to nothing, so no
# code is present for them; everything else counts.
forbidden_re='^('
forbidden_re+='malloc|free|calloc|realloc|memalign|_malloc_r|_free_r|_calloc_r|_realloc_r'   # heap
forbidden_re+='|_Zn[wa]j.*'                                                                   # operator new / new[]
forbidden_re+='|__cxa_throw|__cxa_allocate_exception|__cxa_begin_catch|__cxa_rethrow'         # exceptions
forbidden_re+='|__gxx_personality_v0'
forbidden_re+='|__aeabi_d[a-z0-9]*|__aeabi_[a-z0-9]+2d|__aeabi_cdr?cmp[a-z]*'                 # double, EABI names
forbidden_re+='|__[a-z]+df[23]|__extendsfdf2|__truncdfsf2|__float(un)?[sdt]idf|__fixuns?df[sdt]i'  # double, libgcc names
forbidden_re+=')$'
mapfile -t forbidden < <("$NM" "$elf" | awk '{ print $(NF-1), $NF }' |
                         awk '$1 != "w" && $1 != "v" { print $2 }' |
                         grep -E "$forbidden_re" | sort -u || true)

json_list=""
for s in "${forbidden[@]}"; do json_list+="${json_list:+,}\"$s\""; done
printf '{"flash_bytes":%d,"ram_bytes":%d,"flash_budget":%d,"ram_budget":%d,"forbidden":[%s]}\n' \
  "$flash_bytes" "$ram_bytes" "$FLASH_BUDGET" "$RAM_BUDGET" "$json_list"

status=0
if (( ${#forbidden[@]} > 0 )); then
  echo "check_elf: FAIL: forbidden symbols linked: ${forbidden[*]} (see the map file's cross reference for who pulls them in)" >&2
  status=1
fi
if (( flash_bytes > FLASH_BUDGET )); then
  echo "check_elf: FAIL: flash $flash_bytes B > budget $FLASH_BUDGET B" >&2
  status=1
fi
if (( ram_bytes > RAM_BUDGET )); then
  echo "check_elf: FAIL: static RAM $ram_bytes B (stack $stack_bytes B included) > budget $RAM_BUDGET B" >&2
  status=1
fi
exit "$status"
