#!/usr/bin/env python3
"""Completes the header of an application linked for the bootloader's slot: the update image.

usage: fw_image.py <feeder-fw.bin> <out.img>  |  fw_image.py --check <file.img>

The linked .bin starts with the header app_header.cpp leaves (firmware/boot/include/feeder/boot/
update.hpp, AppHeader): format, header size, schema hash and version set, magic, size and CRCs 0.
This writes the size, the CRC-32 of the body (bytes 256..end), the magic and the CRC-32 of the
header, and prints what an update's begin sends (size, CRC-32 of the whole file, schema hash).
"""
import json
import struct
import sys
import zlib

MAGIC = 0x50414446  # "FDAP", kAppMagic
FORMAT = 1
HEADER_BYTES = 256
SLOT_BYTES = 39 * 1024  # kAppSlotBytes
FMT = "<IHHIIIBBBBI"  # AppHeader, 28 bytes, little-endian as on the chip


def fail(msg):
    print(f"fw_image: {msg}", file=sys.stderr)
    sys.exit(1)


def describe(img):
    magic, fmt, hdr, size, body, schema, ma, mi, pa, hw, hcrc = struct.unpack_from(FMT, img)
    return {"image_bytes": len(img), "image_crc32": zlib.crc32(img) & 0xFFFFFFFF, "schema_hash": schema,
            "version": f"{ma}.{mi}.{pa}", "hw_revision": hw}


def check(img):
    magic, fmt, hdr, size, body, schema, *_rest, hcrc = struct.unpack_from(FMT, img)
    if magic != MAGIC or fmt != FORMAT or hdr != HEADER_BYTES:
        fail("no application header (magic, format, header size)")
    if size != len(img) or size > SLOT_BYTES:
        fail(f"header says {size} B, the file has {len(img)} B (slot {SLOT_BYTES} B)")
    if zlib.crc32(img[:24]) & 0xFFFFFFFF != hcrc:
        fail("header CRC does not match")
    if zlib.crc32(img[HEADER_BYTES:]) & 0xFFFFFFFF != body:
        fail("body CRC does not match")


def main(argv):
    if len(argv) == 3 and argv[1] == "--check":
        img = open(argv[2], "rb").read()
        check(img)
        print(json.dumps(describe(img)))
        return
    if len(argv) != 3:
        fail(__doc__.strip().splitlines()[2])
    raw = bytearray(open(argv[1], "rb").read())
    if len(raw) < HEADER_BYTES + 8:
        fail(f"{argv[1]}: {len(raw)} B is no application")
    if len(raw) > SLOT_BYTES:
        fail(f"{argv[1]}: {len(raw)} B does not fit the {SLOT_BYTES} B slot")
    magic, fmt, hdr, size, body, schema, ma, mi, pa, hw, hcrc = struct.unpack_from(FMT, raw)
    if fmt != FORMAT or hdr != HEADER_BYTES or magic != 0 or size != 0:
        fail(f"{argv[1]}: not linked with app_header.cpp at its start (format {fmt}, header {hdr})")
    body = zlib.crc32(raw[HEADER_BYTES:]) & 0xFFFFFFFF
    struct.pack_into(FMT, raw, 0, MAGIC, fmt, hdr, len(raw), body, schema, ma, mi, pa, hw, 0)
    struct.pack_into("<I", raw, 24, zlib.crc32(raw[:24]) & 0xFFFFFFFF)
    check(bytes(raw))
    open(argv[2], "wb").write(raw)
    print(json.dumps(describe(bytes(raw))))


if __name__ == "__main__":
    main(sys.argv)
