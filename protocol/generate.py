#!/usr/bin/env python3
"""Generates the dispenser's register table, gateway codec, DDS IDL and register map from feeder-registers.json.

Standard library only (Debian's python3). Usage:
    generate.py --schema protocol/feeder-registers.json --out build/generated/protocol
    generate.py --schema protocol/feeder-registers.json --check      # validate and print the hash

Writes, under --out:
    feeder/proto/registers.hpp   freestanding C++ (stdint.h/stddef.h only): constants, tables, lookups
    feeder/proto/codec.hpp       host C++: one struct per block, encode/decode with range checks
    feeder.idl                   DDS IDL of the bridge's topics
    register-map.md              the register map as a vendor's manual would print it

A bad schema exits 1 with one line per problem, each naming the register (or block, enum, topic).

Schema hash (kSchemaHash, register id_schema_hash): the first 4 bytes, big-endian, of SHA-256 over
the UTF-8 text of the canonical form, which is one line per register, ordered by table ("input"
before "holding") then address, array registers as one line:
    "{table} {address:04x} {name} {type} {count} {access} {scale} {min} {max} {unit}\\n"
where scale is printf "%.9g", min/max are decimal integers for integer types and "%.9g" for f32,
and unit is "-" when empty; followed by one line per enumeration value, enumerations by name,
values by value:
    "enum {enum} {kind} {value} {name}\\n"
Descriptions, defaults, block layout and topics do not enter the hash: they do not change what a
register means on the wire. tests/unit/test_protocol.cpp recomputes it the same way.
"""

import argparse
import hashlib
import json
import math
import os
import re
import sys

TYPES = {  # name: (words, code, raw min, raw max, C type)
    "u16": (1, 0, 0, 0xFFFF, "uint16_t"),
    "i16": (1, 1, -0x8000, 0x7FFF, "int16_t"),
    "u32": (2, 2, 0, 0xFFFFFFFF, "uint32_t"),
    "i32": (2, 3, -0x80000000, 0x7FFFFFFF, "int32_t"),
    "f32": (2, 4, None, None, "float"),
}
TABLES = {"input": 0, "holding": 1}  # input: FC 0x04; holding: FC 0x03, 0x06, 0x10
ACCESS = {"R": 1, "W": 2, "RW": 3}   # bit 0 readable, bit 1 writable
NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")
TOPIC_RE = re.compile(r"^[A-Z][A-Za-z0-9]*$")
IDL_TYPES = {"boolean", "octet", "short", "unsigned short", "long", "unsigned long", "long long",
             "unsigned long long", "float", "double", "string"}
IDL_OF = {"u16": "unsigned short", "i16": "short", "u32": "unsigned long", "i32": "long", "f32": "float"}
F32_MAX = 3.4028234663852886e38
# IDL 4.2 keywords: a field may not collide with one, case-insensitively (idlc refuses the file)
IDL_KEYWORDS = set("""abstract any alias attribute bitfield bitmask bitset boolean case char component connector
    const consumes context custom default double exception emits enum eventtype factory false finder fixed float
    getraises getter home import in inout interface local long manages map mirrorport module multiple native
    object octet oneway out primarykey private port porttype provides public publishes raises readonly setraises
    setter sequence short string struct supports switch true truncatable typedef typeid typename typeprefix
    unsigned union uses valuebase valuetype void wchar wstring int8 uint8 int16 int32 int64 uint16 uint32 uint64""".split())
EXCEPTIONS = [  # code, name, when this unit answers it
    (0x01, "illegal_function", "function code other than 0x03, 0x04, 0x06, 0x08 (sub-function 0) and 0x10"),
    (0x02, "illegal_data_address", "an address not in the map, a request starting or ending inside a 32-bit value, a write to a read-only register, a 32-bit value or an atomic block written in part (also by FC 0x06), quantity 0 or above 125 (read) / 123 (write)"),
    (0x03, "illegal_data_value", "a value outside its range, not one of its enumeration's values, a wrong key, a commit whose CRC does not match, byte count not 2 x quantity"),
    (0x04, "server_device_failure", "flash write failed"),
    (0x06, "server_device_busy", "configuration commit while a dose runs"),
]


class SchemaError(Exception):
    pass


def as_int(v, what, errors):
    """Integers may be written as JSON numbers or "0x.." strings (addresses read better in hex)."""
    if isinstance(v, bool):
        errors.append(f"{what}: expected an integer, got {v!r}")
        return None
    if isinstance(v, int):
        return v
    if isinstance(v, str):
        try:
            return int(v, 0)
        except ValueError:
            pass
    if isinstance(v, float) and v.is_integer():
        return int(v)
    errors.append(f"{what}: expected an integer, got {v!r}")
    return None


def camel(name):
    return "".join(p[:1].upper() + p[1:] for p in name.split("_") if p)


def fmt_g(x):
    return "%.9g" % x


# ------------------------------------------------------------------------------------------
# Loading and validation: everything is checked before anything is written, so a bad schema
# never leaves half a set of outputs behind.
# ------------------------------------------------------------------------------------------
def load(path):
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise SchemaError(f"{path}: {e}")
    errors = []
    schema = validate(doc, errors)
    if errors:
        raise SchemaError("\n".join(errors))
    return schema


def validate(doc, errors):
    if not isinstance(doc, dict):
        errors.append("top level: expected an object")
        return None
    for k in ("schema", "version", "word_order", "enums", "blocks", "constants"):
        if k not in doc:
            errors.append(f"top level: missing '{k}'")
    if errors:
        return None
    version = as_int(doc["version"], "version", errors)
    if version is not None and not 1 <= version <= 0xFFFF:
        errors.append("version: must be 1..65535")
    if doc["word_order"] != "high_word_first":
        errors.append("word_order: only 'high_word_first' is supported")
    limits = doc.get("limits", {})
    max_read = as_int(limits.get("max_read_words", 125), "limits.max_read_words", errors) or 125
    max_write = as_int(limits.get("max_write_words", 123), "limits.max_write_words", errors) or 123

    # Generated identifiers come from names, one C++ scope per kind (kReg..., k<Constant>,
    # enum namespaces, block structs/kBlock...): names must be unique within their kind.
    names = {}

    def claim(name, what):
        kind = what.split(" ", 1)[0]
        if not isinstance(name, str) or not NAME_RE.match(name):
            errors.append(f"{what}: name {name!r} must match {NAME_RE.pattern}")
            return False
        if (kind, name) in names:
            errors.append(f"{what}: name '{name}' already used by {names[(kind, name)]}")
            return False
        names[(kind, name)] = what
        return True

    constants = []
    for i, c in enumerate(doc["constants"]):
        what = f"constant '{c.get('name', i)}'"
        if claim(c.get("name"), what):
            v = as_int(c.get("value"), what, errors)
            if v is not None and not 0 <= v <= 0xFFFFFFFF:
                errors.append(f"{what}: value must fit in 32 bits unsigned")
            constants.append({"name": c["name"], "value": v, "description": c.get("description", "")})

    enums = {}
    for i, e in enumerate(doc["enums"]):
        what = f"enum '{e.get('name', i)}'"
        if not claim(e.get("name"), what):
            continue
        kind = e.get("kind", "values")
        if kind not in ("values", "bits"):
            errors.append(f"{what}: kind must be 'values' or 'bits'")
        vals, seen_v, seen_n = [], set(), set()
        for j, v in enumerate(e.get("values", [])):
            vn = v.get("name")
            vw = f"{what} value '{vn}'"
            if not isinstance(vn, str) or not NAME_RE.match(vn) or vn in seen_n:
                errors.append(f"{vw}: bad or repeated name")
                continue
            val = as_int(v.get("value"), vw, errors)
            if val is None:
                continue
            if kind == "bits" and not 0 <= val <= 31:
                errors.append(f"{vw}: bit number must be 0..31")
            if kind == "values" and not 0 <= val <= 0xFFFF:
                errors.append(f"{vw}: value must be 0..65535")
            if val in seen_v:
                errors.append(f"{vw}: value {val} repeated")
            seen_v.add(val)
            seen_n.add(vn)
            vals.append({"name": vn, "value": val, "description": v.get("description", "")})
        if not vals:
            errors.append(f"{what}: no values")
        enums[e["name"]] = {"name": e["name"], "kind": kind, "description": e.get("description", ""),
                            "values": sorted(vals, key=lambda x: x["value"])}

    blocks, regs = [], []
    for i, b in enumerate(doc["blocks"]):
        what = f"block '{b.get('name', i)}'"
        if not claim(b.get("name"), what):
            continue
        table = b.get("table")
        if table not in TABLES:
            errors.append(f"{what}: table must be 'input' or 'holding'")
            continue
        access = b.get("access")
        if access not in ACCESS:
            errors.append(f"{what}: access must be R, W or RW")
            continue
        if table == "input" and access != "R":
            errors.append(f"{what}: input registers are read-only (access R)")
        start = as_int(b.get("start"), f"{what} start", errors)
        size = as_int(b.get("size"), f"{what} size", errors)
        if start is None or size is None:
            continue
        if size < 1 or start < 0 or start + size > 0x10000:
            errors.append(f"{what}: start/size outside 0x0000..0xFFFF")
        prefix = b.get("prefix", "")
        blk = {"name": b["name"], "table": table, "access": access, "start": start, "size": size,
               "prefix": prefix, "atomic": bool(b.get("atomic", False)), "staged": bool(b.get("staged", False)),
               "broadcast": bool(b.get("broadcast", False)), "description": b.get("description", ""),
               "registers": []}
        if blk["broadcast"] and access != "W":
            errors.append(f"{what}: broadcast blocks are write-only (access W)")
        # remote: the gateway may reach the block through the bridge's register tunnel (RegisterRequest)
        remote = b.get("remote", False)
        if not isinstance(remote, bool):
            errors.append(f"{what}: remote must be true or false, got {remote!r}")
            remote = False
        if remote and blk["broadcast"]:
            errors.append(f"{what}: a broadcast block goes to address 0, never through the tunnel (remote)")
        blk["remote"] = remote
        if blk["staged"] and access != "RW":
            errors.append(f"{what}: staged (committed) blocks are RW")
        if not blk["description"]:
            errors.append(f"{what}: missing description")
        cursor = start
        for j, r in enumerate(b.get("registers", [])):
            reg = validate_register(r, j, blk, enums, claim, errors)
            if reg is None:
                continue
            # contiguous from the block start: one request reads or writes the whole block, and
            # the codec's word array has no holes
            if reg["address"] != cursor and reg["address"] >= start:
                errors.append(f"register '{reg['name']}': address 0x{reg['address']:04X} leaves a hole or "
                              f"goes back in block '{blk['name']}' (expected 0x{cursor:04X})")
            cursor = reg["address"] + reg["words"]
            if reg["address"] < start or cursor > start + size:
                errors.append(f"register '{reg['name']}': 0x{reg['address']:04X}..0x{cursor - 1:04X} outside "
                              f"block '{blk['name']}' (0x{start:04X}..0x{start + size - 1:04X})")
            blk["registers"].append(reg)
            regs.append(reg)
        if not blk["registers"]:
            errors.append(f"{what}: no registers")
            continue
        blk["words"] = cursor - start
        limit = max_write if "W" in access else max_read
        if blk["words"] > limit:
            errors.append(f"{what}: {blk['words']} words, more than one request carries ({limit})")
        if blk["prefix"] and any(not r["name"].startswith(prefix) for r in blk["registers"]):
            bad = next(r["name"] for r in blk["registers"] if not r["name"].startswith(prefix))
            errors.append(f"register '{bad}': does not start with its block's prefix '{prefix}'")
        blocks.append(blk)

    # overlaps, per table: registers first (names the two registers), then the blocks' reserved ranges
    for table in TABLES:
        spans = sorted((r["address"], r["address"] + r["words"] - 1, r["name"]) for r in regs if r["table"] == table)
        for (a0, a1, an), (b0, b1, bn) in zip(spans, spans[1:]):
            if b0 <= a1:
                errors.append(f"register '{bn}' (0x{b0:04X}..0x{b1:04X}) overlaps register '{an}' "
                              f"(0x{a0:04X}..0x{a1:04X}) in the {table} table")
        bspans = sorted((b["start"], b["start"] + b["size"] - 1, b["name"]) for b in blocks if b["table"] == table)
        for (a0, a1, an), (b0, b1, bn) in zip(bspans, bspans[1:]):
            if b0 <= a1:
                errors.append(f"block '{bn}' (0x{b0:04X}..0x{b1:04X}) overlaps block '{an}' "
                              f"(0x{a0:04X}..0x{a1:04X}) in the {table} table")

    by_name = {r["name"]: r for r in regs}
    topics = []
    # Enumerations of topic fields (not of registers): declared in a topic's "enums", usable by any topic;
    # generated into the gateway's messages.hpp, and not part of the schema hash (not on the Modbus wire).
    topic_enums = {}
    for t in doc.get("topics", []):
        for e in t.get("enums", []) if isinstance(t, dict) else []:
            what = f"enum '{e.get('name')}' of topic '{t.get('name')}'"
            if not claim(e.get("name"), what):
                continue
            vals, seen_v, seen_n = [], set(), set()
            for v in e.get("values", []):
                vn, vw = v.get("name"), f"{what} value '{v.get('name')}'"
                val = as_int(v.get("value"), vw, errors)
                if not isinstance(vn, str) or not NAME_RE.match(vn) or vn in seen_n or val is None:
                    errors.append(f"{vw}: bad or repeated name, or no value")
                    continue
                if not 0 <= val <= 0xFFFF or val in seen_v:
                    errors.append(f"{vw}: value must be 0..65535 and not repeated")
                seen_v.add(val)
                seen_n.add(vn)
                vals.append({"name": vn, "value": val, "description": v.get("description", "")})
            if not vals:
                errors.append(f"{what}: no values")
            topic_enums[e["name"]] = {"name": e["name"], "description": e.get("description", ""),
                                      "values": sorted(vals, key=lambda x: x["value"])}
    for i, t in enumerate(doc.get("topics", [])):
        tname = t.get("name")
        what = f"topic '{tname}'"
        if not isinstance(tname, str) or not TOPIC_RE.match(tname):
            errors.append(f"{what}: name must be CamelCase")
            continue
        if t.get("extensibility") not in ("final", "appendable"):
            errors.append(f"{what}: extensibility must be 'final' or 'appendable'")
        fields, seen = [], set()
        for f in t.get("fields", []):
            fn = f.get("name")
            fw = f"{what} field '{fn}'"
            if not isinstance(fn, str) or not NAME_RE.match(fn) or fn in seen:
                errors.append(f"{fw}: bad or repeated name")
                continue
            seen.add(fn)
            if fn.lower() in IDL_KEYWORDS:
                errors.append(f"{fw}: '{fn}' is an IDL keyword")
                continue
            fld = {"name": fn, "key": bool(f.get("key", False)), "description": f.get("description", ""),
                   "local": bool(f.get("local", False))}
            for k in ("cpp_name", "cpp_type", "cpp_default", "cpp_description"):
                if k in f:
                    if not isinstance(f[k], str) or not f[k]:
                        errors.append(f"{fw}: {k} must be a non-empty string")
                    fld[k] = f[k]
            if fld["local"]:
                # in the gateway's struct only, never on the wire: no IDL type, a C++ one
                if "register" in f or "type" in f or "key" in f or "array" in f or "cpp_type" not in f:
                    errors.append(f"{fw}: a local field has a cpp_type and no register, type, array or key")
                    continue
                fields.append(fld)
                continue
            if "register" in f:
                r = by_name.get(f["register"])
                if r is None:
                    errors.append(f"{fw}: unknown register '{f['register']}'")
                    continue
                if r["count"] != 1:
                    errors.append(f"{fw}: array register '{r['name']}' cannot be a topic field")
                    continue
                fld["register"] = r
                fld["idl"] = IDL_OF[r["type"]] if r["scale"] == 1 else "float"
                fld["description"] = fld["description"] or r["description"]
            else:
                ty = f.get("type", "")
                base = re.sub(r"<\d+>$", "", ty)
                if base not in IDL_TYPES:
                    errors.append(f"{fw}: IDL type {ty!r} not supported")
                    continue
                fld["idl"] = ty
            if "array" in f:
                # a fixed-size array (IDL `T name[N];`): a plain C array in the DDS type, so samples stay
                # free of heap memory; std::array<T, N> in the gateway's struct
                n = f["array"]
                if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 4096:
                    errors.append(f"{fw}: array must be a length 1..4096, got {n!r}")
                    continue
                if "register" in f or fld["key"] or fld["idl"] not in IDL_C or "cpp_type" in f:
                    errors.append(f"{fw}: an array field has a numeric IDL type, no register, key or cpp_type")
                    continue
                fld["array"] = n
            if "enum" in f:
                e = f["enum"]
                if "register" in f:
                    errors.append(f"{fw}: a register field takes its register's enum")
                elif e not in topic_enums:
                    errors.append(f"{fw}: unknown topic enum {e!r} (declare it in a topic's \"enums\")")
                elif fld["idl"] not in ("octet", "unsigned short", "unsigned long") or "array" in fld:
                    errors.append(f"{fw}: an enum field is an unsigned integer (octet, unsigned short or long)")
                else:
                    fld["enum"] = e
            fields.append(fld)
        topic = {"name": tname, "extensibility": t.get("extensibility"), "why": t.get("why", ""),
                 "fields": fields, "cpp": None}
        if "cpp" in t:
            topic["cpp"] = validate_topic_cpp(t["cpp"], topic, blocks, enums, what, errors)
        topics.append(topic)

    for blk in blocks:
        if blk["staged"]:
            validate_app_paths(blk, errors)

    return {"name": doc["schema"], "version": version, "title": doc.get("title", doc["schema"]),
            "notes": doc.get("notes", ""), "constants": constants, "enums": enums, "blocks": blocks,
            "registers": regs, "topics": topics, "topic_enums": topic_enums, "max_read": max_read,
            "max_write": max_write}


CPP_ID_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
APP_PATH_RE = re.compile(r"^[a-z_][a-z0-9_]*(\[\*\])?(\.[a-z_][a-z0-9_]*(\[\*\])?)*$")
IDL_C = {"boolean": "bool", "octet": "uint8_t", "short": "int16_t", "unsigned short": "uint16_t", "long": "int32_t",
         "unsigned long": "uint32_t", "long long": "int64_t", "unsigned long long": "uint64_t", "float": "float",
         "double": "double"}


def validate_topic_cpp(c, topic, blocks, enums, what, errors):
    """The gateway's plain C++ struct of a topic: name, blocks nested whole (proto::<Block> member),
    per field its C++ name/type/default; the DDS mappings are generated from the same list."""
    if not isinstance(c, dict) or not isinstance(c.get("struct"), str) or not CPP_ID_RE.match(c["struct"]):
        errors.append(f"{what}: cpp.struct must be a C++ identifier")
        return None
    by_block = {b["name"]: b for b in blocks}
    nest = c.get("nest", {})
    if not isinstance(nest, dict):
        errors.append(f"{what}: cpp.nest must map a member name to a block")
        nest = {}
    nest_of = {}
    for member, bname in nest.items():
        if not CPP_ID_RE.match(member) or bname not in by_block:
            errors.append(f"{what}: cpp.nest '{member}': unknown block '{bname}'")
            continue
        nest_of[bname] = member
    fields = []
    for f in topic["fields"]:
        fw = f"{what} field '{f['name']}'"
        r = f.get("register")
        g = {"topic_field": f["name"], "local": f["local"], "description": f.get("cpp_description", f["description"]),
             "member": None}
        # a register of a nested block is that struct's member, unless cpp_name makes it one of its own
        if r is not None and r["block"] in nest_of and "cpp_name" not in f:
            if any(k in f for k in ("cpp_type", "cpp_default")):
                errors.append(f"{fw}: a field of a nested block takes the block struct's type")
            g["member"] = nest_of[r["block"]]
            g["path"] = f"{nest_of[r['block']]}.{r['field']}"
            g["type"] = field_ctype(r)
        else:
            name = f.get("cpp_name", f["name"])
            if not CPP_ID_RE.match(name):
                errors.append(f"{fw}: cpp_name {name!r} is not a C++ identifier")
            g["path"] = name
            if f.get("array"):
                g["type"] = f"std::array<{IDL_C[f['idl']]}, {f['array']}>"
                g["array"] = f["array"]
            elif "cpp_type" in f:
                g["type"] = f["cpp_type"]
            elif r is not None:
                g["type"] = field_ctype(r)
            elif f["idl"].startswith("string"):
                g["type"] = "std::string"
            else:
                g["type"] = IDL_C.get(f["idl"])
            g["init"] = "" if g["type"] == "std::string" else "{}"
            if "cpp_default" in f:
                d = f["cpp_default"]
                if r is not None and r["enum"] in enums:  # an unknown enum is the register's error already
                    vals = {v["name"] for v in enums[r["enum"]]["values"]}
                    if d not in vals:
                        errors.append(f"{fw}: cpp_default '{d}' is not a value of enum '{r['enum']}'")
                    g["init"] = f"{{proto::{r['enum']}::k{camel(d)}}}"
                else:
                    g["init"] = f"{{{d}}}"
        if not f["local"]:
            if f["idl"] == "string":
                errors.append(f"{fw}: an unbounded string has no mapping; give it a bound (string<N>)")
            elif not f["idl"].startswith("string") and f["idl"] not in IDL_C:
                errors.append(f"{fw}: IDL type {f['idl']!r} has no C mapping")
            g["idl"] = f["idl"]
        fields.append(g)
    paths = [g["path"] for g in fields]
    for dup in sorted({p for p in paths if paths.count(p) > 1}):
        errors.append(f"{what}: C++ field '{dup}' used twice")
    return {"struct": c["struct"], "description": c.get("description", ""), "nest": nest_of, "fields": fields}


def validate_app_paths(blk, errors):
    """Every register of a staged block names the firmware field it configures ("app": root.path,
    e.g. "dose.max_dose_g"; "[*]" = every element of an array, encode reads element app_from), with
    app = wire x app_scale; "app": null keeps it in the image only (ConfigImageOnly)."""
    for r in blk["registers"]:
        what = f"register '{r['name']}'"
        if "app" not in r["raw"]:
            errors.append(f"{what}: a staged register needs \"app\" (the firmware field, or null for image-only)")
            continue
        app = r["raw"]["app"]
        scale = r["raw"].get("app_scale", 1)
        src = r["raw"].get("app_from", 0)
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not math.isfinite(scale) or scale <= 0:
            errors.append(f"{what}: app_scale must be a positive number")
            scale = 1
        if isinstance(src, bool) or not isinstance(src, int) or not 0 <= src <= 15:
            errors.append(f"{what}: app_from must be an element index 0..15")
            src = 0
        if app is not None:
            if not isinstance(app, str) or not APP_PATH_RE.match(app) or app.count("[*]") > 1:
                errors.append(f"{what}: app {app!r} must be root.member.member (one [*] at most)")
                continue
            if app.split(".")[0].split("[")[0] == "image_only":
                errors.append(f"{what}: 'image_only' is the root of the null fields")
                continue
            if r["type"] == "f32" and scale != 1:
                errors.append(f"{what}: an f32 register carries the firmware's value (app_scale 1)")
            if scale != 1 and r["type"] == "u32":
                errors.append(f"{what}: a scaled firmware value needs a 16-bit or i32 register")
        elif "app_scale" in r["raw"] or "app_from" in r["raw"]:
            errors.append(f"{what}: app_scale/app_from need an app field")
        r["app"] = app
        r["app_scale"] = scale
        r["app_from"] = src


def validate_register(r, j, blk, enums, claim, errors):
    rname = r.get("name", f"#{j} of block {blk['name']}")
    what = f"register '{rname}'"
    if not claim(r.get("name"), what):
        return None
    typ = r.get("type")
    if typ not in TYPES:
        errors.append(f"{what}: type {typ!r} is not one of {', '.join(TYPES)}")
        return None
    words1, code, tmin, tmax, _ = TYPES[typ]
    addr = as_int(r.get("address"), f"{what} address", errors)
    count = as_int(r.get("count", 1), f"{what} count", errors)
    if addr is None or count is None:
        return None
    if not 1 <= count <= 32:
        errors.append(f"{what}: count must be 1..32 (large arrays belong in a window)")
        return None
    if r.get("access") != blk["access"]:
        errors.append(f"{what}: access {r.get('access')!r} differs from its block's ({blk['access']})")
    unit = r.get("unit", "")
    if not isinstance(unit, str) or "|" in unit or "\n" in unit:
        errors.append(f"{what}: bad unit {unit!r}")
        unit = ""
    scale = r.get("scale", 1)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not math.isfinite(scale) or scale <= 0:
        errors.append(f"{what}: scale must be a positive number")
        scale = 1
    if typ == "f32" and scale != 1:
        errors.append(f"{what}: f32 registers carry engineering values, scale must be 1")
    if not r.get("description"):
        errors.append(f"{what}: missing description")
    lo, hi = r.get("min"), r.get("max")
    if typ == "f32":
        ok = all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                 and abs(v) <= F32_MAX for v in (lo, hi))
        if not ok:
            errors.append(f"{what}: min/max must be finite numbers within float range")
            return None
        lo, hi = float(lo), float(hi)
    else:
        if isinstance(lo, float) or isinstance(hi, float):
            errors.append(f"{what}: min/max of an integer register are raw integers")
            return None
        lo = as_int(lo, f"{what} min", errors)
        hi = as_int(hi, f"{what} max", errors)
        if lo is None or hi is None:
            return None
        if lo < tmin or hi > tmax:
            errors.append(f"{what}: range {lo}..{hi} does not fit {typ} ({tmin}..{tmax})")
    if lo > hi:
        errors.append(f"{what}: min {lo} > max {hi}")
    enum = r.get("enum")
    if enum is not None:
        e = enums.get(enum)
        if e is None:
            errors.append(f"{what}: unknown enum '{enum}'")
        elif typ == "f32":
            errors.append(f"{what}: an enum needs an integer type")
        elif e["kind"] == "values":
            outside = [v["name"] for v in e["values"] if not lo <= v["value"] <= hi]
            if outside:
                errors.append(f"{what}: enum '{enum}' values {outside} outside {lo}..{hi}")
        else:
            mask = sum(1 << v["value"] for v in e["values"])
            if mask > hi or max(v["value"] for v in e["values"]) >= 16 * words1:
                errors.append(f"{what}: bits of '{enum}' do not fit the range / type")
    default = r.get("default")
    if default is not None:
        if typ == "f32":
            ok = isinstance(default, (int, float)) and not isinstance(default, bool) and lo <= default <= hi
        else:
            d = as_int(default, f"{what} default", errors)
            ok = d is not None and lo <= d <= hi
        if not ok:
            errors.append(f"{what}: default {default!r} outside {lo}..{hi}")
    field = rname[len(blk["prefix"]):] if blk["prefix"] and rname.startswith(blk["prefix"]) else rname
    if not NAME_RE.match(field or "-"):
        errors.append(f"{what}: nothing left of the name after the block prefix")
    return {"name": rname, "field": field, "address": addr, "type": typ, "count": count,
            "words": words1 * count, "elem_words": words1, "type_code": code, "access": blk["access"],
            "table": blk["table"], "block": blk["name"], "unit": unit, "scale": scale, "min": lo, "max": hi,
            "enum": enum, "default": default, "description": r.get("description", ""), "raw": r}


# ------------------------------------------------------------------------------------------
# Hash: see the module docstring; the test recomputes exactly this text.
# ------------------------------------------------------------------------------------------
def canonical(schema):
    lines = []
    order = sorted(schema["registers"], key=lambda r: (TABLES[r["table"]], r["address"]))
    for r in order:
        if r["type"] == "f32":
            lo, hi = fmt_g(r["min"]), fmt_g(r["max"])
        else:
            lo, hi = str(r["min"]), str(r["max"])
        lines.append(f"{r['table']} {r['address']:04x} {r['name']} {r['type']} {r['count']} {r['access']} "
                     f"{fmt_g(r['scale'])} {lo} {hi} {r['unit'] or '-'}\n")
    for name in sorted(schema["enums"]):
        e = schema["enums"][name]
        for v in e["values"]:
            lines.append(f"enum {name} {e['kind']} {v['value']} {v['name']}\n")
    return "".join(lines)


def schema_hash(schema):
    return int.from_bytes(hashlib.sha256(canonical(schema).encode("utf-8")).digest()[:4], "big")


# ------------------------------------------------------------------------------------------
# Output helpers
# ------------------------------------------------------------------------------------------
def c_str(s):
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def c_float(x):
    # 9 significant digits round-trip a float; always a float literal (never double arithmetic)
    s = fmt_g(float(x))
    if "e" not in s and "." not in s and "inf" not in s:
        s += ".0"
    return s + "f"


def c_int64(v):
    # INT32_MIN / INT64 literals: write the most negative values without overflow warnings
    if v == -0x80000000:
        return "(-2147483647 - 1)"
    return str(v)


def elements(r):
    """Array registers become one table row per element, so the slave finds each by address."""
    if r["count"] == 1:
        return [(r["name"], r["address"])]
    return [(f"{r['name']}[{i}]", r["address"] + i * r["elem_words"]) for i in range(r["count"])]


def range_text(r):
    if r["type"] == "f32":
        return f"{fmt_g(r['min'])} .. {fmt_g(r['max'])}"
    if r["scale"] != 1:
        return f"{r['min']} .. {r['max']} ({fmt_g(r['min'] * r['scale'])} .. {fmt_g(r['max'] * r['scale'])} {r['unit']})"
    if r["enum"] and r["max"] > 255:  # keys read better in hex
        return f"0x{r['min']:04X} .. 0x{r['max']:04X}"
    return f"{r['min']} .. {r['max']}"


HEADER = "// GENERATED by protocol/generate.py from protocol/feeder-registers.json. Do not edit: change the schema.\n"


# ------------------------------------------------------------------------------------------
# feeder/proto/registers.hpp (firmware and host)
# ------------------------------------------------------------------------------------------
def gen_registers(s, h):
    o = [HEADER,
         "// Register table of the dispenser's Modbus slave: constants, per-register limits, lookups.\n",
         "// Freestanding: stdint.h/stddef.h only, constexpr tables in flash, no heap.\n",
         "#pragma once\n#include <stddef.h>\n#include <stdint.h>\n\n",
         "namespace feeder {\nnamespace proto {\n\n",
         f"constexpr uint16_t kSchemaVersion = {s['version']};\n",
         f"constexpr uint32_t kSchemaHash = 0x{h:08X}u;  // SHA-256 of the canonical register list, first 32 bits\n",
         f"constexpr uint16_t kMaxReadWords = {s['max_read']};\n",
         f"constexpr uint16_t kMaxWriteWords = {s['max_write']};\n\n"]
    for c in s["constants"]:
        v = f"0x{c['value']:X}u" if c["value"] > 255 else f"{c['value']}u"
        o.append(f"constexpr uint32_t k{camel(c['name'])} = {v};  // {c['description']}\n")
    o.append("\nenum Type : uint8_t { kU16 = 0, kI16 = 1, kU32 = 2, kI32 = 3, kF32 = 4 };\n")
    o.append("enum Access : uint8_t { kRead = 1, kWrite = 2, kReadWrite = 3 };  // bit 0 read, bit 1 write\n")
    o.append("enum Table : uint8_t { kInput = 0, kHolding = 1 };  // FC 0x04; FC 0x03/0x06/0x10\n")
    o.append("// kRemote: the gateway may reach the block through the bridge's register tunnel (RegisterRequest).\n")
    o.append("enum BlockFlags : uint8_t { kAtomic = 1, kStaged = 2, kBroadcast = 4, kRemote = 8 };\n\n")
    o.append("// Modbus exception codes this slave answers with.\n")
    for code, name, why in EXCEPTIONS:
        o.append(f"constexpr uint8_t kEx{camel(name)} = 0x{code:02X};  // {why}\n")
    o.append("constexpr uint8_t kExNone = 0;\n\n")

    o.append("// Enumerations: values of the registers that carry them (bit numbers for bit sets).\n")
    for e in s["enums"].values():
        o.append(f"namespace {e['name']} {{  // {e['description']}\n")
        for v in e["values"]:
            if e["kind"] == "bits":
                o.append(f"constexpr uint32_t k{camel(v['name'])} = 1u << {v['value']};\n")
            else:
                o.append(f"constexpr uint16_t k{camel(v['name'])} = 0x{v['value']:04X};\n")
        if e["kind"] == "bits":
            mask = sum(1 << v["value"] for v in e["values"])
            o.append(f"constexpr uint32_t kMask = 0x{mask:X}u;\n")
            o.append("constexpr bool valid(uint32_t v) { return (v & ~kMask) == 0; }\n")
        else:
            cond = " || ".join(f"v == 0x{v['value']:04X}" for v in e["values"])
            o.append(f"constexpr bool valid(uint32_t v) {{ return {cond}; }}\n")
        # the schema's value names, for logs and the gateway's JSON (an unused inline costs no flash);
        # for a bit set, the name of bit number v
        cases = " ".join(f"case {v['value']}: return \"{v['name']}\";" for v in e["values"])
        o.append(f"constexpr const char* name(uint32_t v) {{ switch (v) {{ {cases} default: return nullptr; }} }}\n")
        o.append(f"}}  // namespace {e['name']}\n")
    o.append("\n// Register addresses (array registers: the first element; elements follow at +words).\n")
    for r in s["registers"]:
        o.append(f"constexpr uint16_t kReg{camel(r['name'])} = 0x{r['address']:04X};\n")
        if r["count"] > 1:
            o.append(f"constexpr uint16_t kReg{camel(r['name'])}Count = {r['count']};\n")
    o.append("\nstruct BlockInfo {\n    uint16_t first;   // first address\n    uint16_t words;   // registers in use (contiguous)\n"
             "    uint16_t reserved;  // span kept for growth\n    uint8_t table;\n    uint8_t access;\n    uint8_t flags;  // BlockFlags\n"
             "#if !defined(FEEDER_PROTO_NO_NAMES)  // the firmware never prints a block's name\n    const char* name;\n#endif\n};\n"
             "#if defined(FEEDER_PROTO_NO_NAMES)\n#define FEEDER_PROTO_BLOCK_NAME(name)\n#else\n#define FEEDER_PROTO_BLOCK_NAME(name) , name\n#endif\n\n")
    o.append("// Blocks by index (RegisterInfo::block).\n")
    for i, b in enumerate(s["blocks"]):
        o.append(f"constexpr uint8_t kBlock{camel(b['name'])} = {i};\n")
    o.append("\nconstexpr BlockInfo kBlocks[] = {\n")
    for b in s["blocks"]:
        flags = " | ".join(f for f, on in (("kAtomic", b["atomic"]), ("kStaged", b["staged"]), ("kBroadcast", b["broadcast"]),
                                           ("kRemote", b["remote"])) if on) or "0"
        o.append(f"    {{0x{b['start']:04X}, {b['words']}, {b['size']}, {'kInput' if b['table'] == 'input' else 'kHolding'}, "
                 f"{ {'R': 'kRead', 'W': 'kWrite', 'RW': 'kReadWrite'}[b['access']]}, {flags} FEEDER_PROTO_BLOCK_NAME({c_str(b['name'])})}},\n")
    o.append("};\nconstexpr size_t kBlockCount = sizeof(kBlocks) / sizeof(kBlocks[0]);\n\n")
    remote = [f"kBlock{camel(b['name'])}" for b in s["blocks"] if b["remote"]]
    o.append("// The blocks the gateway may reach through the bridge's register tunnel (flag kRemote), by index.\n")
    o.append("constexpr uint8_t kRemoteBlocks[] = {" + ", ".join(remote or ["0"]) + "};\n")
    o.append(f"constexpr size_t kRemoteBlockCount = {len(remote)};\n\n")
    o.append("""// One row per register (array registers: one row per element), sorted by address.
// A register's range is kRanges[range]: lo..hi in the register's own type, as 32 bits: integer
// registers the raw register values (u16/u32 as they are, i16/i32 two's complement; value = raw
// * scale in unit), f32 registers the float's bits, in unit (NaN and infinities are refused).
// Read it through min_raw()/max_raw() and min_f()/max_f(). Rows share the few distinct ranges,
// so a row is 8 B in the firmware build (it was 40 B with 64-bit raw and float bounds in each
// row: some 6 KB of the image).
// The firmware build (FEEDER_PROTO_NO_NAMES) keeps an array outside the staged blocks as one row
// of `count` elements (words each): the sample batch's 104 elements would otherwise take 4 KB
// of its flash. A lookup by address then returns the array's row for any element start. The
// firmware never prints a register nor scales one (kConfigFields carries the config's scales):
// it keeps no name, unit or scale.
struct RegisterRange {
    uint32_t lo, hi;
};
struct RegisterInfo {
    uint16_t address;
    uint8_t words;
    uint8_t type : 3;       // Type
    uint8_t access : 2;     // Access
    uint8_t table : 1;      // Table
    uint8_t enum_kind : 2;  // 0 none, 1 values, 2 bits: valid_value() also checks membership
    uint8_t block;          // index into kBlocks
    uint8_t enum_id;        // index of the enumeration (see enum_valid)
    uint8_t count;          // elements in this row (words each): > 1 only for a compact array row
    uint8_t range;          // index into kRanges
#if !defined(FEEDER_PROTO_NO_NAMES)
    const char* name;
    const char* unit;
    float scale;
#endif
};

""")
    o.append("""// The firmware image builds with FEEDER_PROTO_NO_NAMES: it never prints a register's name or
// unit, and the strings with their pointers would cost some 5 KB of its 48 KB of flash.
#if defined(FEEDER_PROTO_NO_NAMES)
#define FEEDER_PROTO_TEXT(name, unit, scale)
#else
#define FEEDER_PROTO_TEXT(name, unit, scale) , name, unit, scale
#endif
// A float bound as the row keeps it (the compiler's own rounding of the literal, as before).
#define FEEDER_PROTO_F32(x) __builtin_bit_cast(uint32_t, x)

""")
    enum_ids = {name: i for i, name in enumerate(s["enums"])}
    o.append("// Membership check of enumeration `id` (the order of the schema's enums).\n")
    o.append("constexpr bool enum_valid(uint8_t id, uint32_t v) {\n    switch (id) {\n")
    for name, i in enum_ids.items():
        o.append(f"    case {i}: return {name}::valid(v);\n")
    o.append("    default: return false;\n    }\n}\n\n")
    block_idx = {b["name"]: i for i, b in enumerate(s["blocks"])}
    blocks_by_name = {b["name"]: b for b in s["blocks"]}

    def range_of(r):
        if r["type"] == "f32":
            return f"FEEDER_PROTO_F32({c_float(r['min'])})", f"FEEDER_PROTO_F32({c_float(r['max'])})"
        # the bounds' 32 bits: a negative bound of a signed register in two's complement
        return tuple(f"0x{v & 0xFFFFFFFF:08X}u" for v in (r["min"], r["max"]))

    ranges = []
    for r in sorted(s["registers"], key=lambda r: (TABLES[r["table"]], r["address"])):
        if range_of(r) not in ranges:
            ranges.append(range_of(r))
    if len(ranges) > 256:
        raise SchemaError(f"{len(ranges)} distinct register ranges: RegisterInfo::range indexes 256 at most")
    o.append("// The distinct ranges of the registers (RegisterInfo::range).\nconstexpr RegisterRange kRanges[] = {\n"
             + "".join(f"    {{{lo}, {hi}}},\n" for lo, hi in ranges) + "};\n\n")

    def row_text(r, addr, ename, count):
        ek = 0 if not r["enum"] else (1 if s["enums"][r["enum"]]["kind"] == "values" else 2)
        eid = enum_ids.get(r["enum"], 0)
        acc = {"R": "kRead", "W": "kWrite", "RW": "kReadWrite"}[r["access"]]
        return (f"    {{0x{addr:04X}, {r['elem_words']}, k{r['type'].upper()}, {acc}, "
                f"{'kInput' if table == 'input' else 'kHolding'}, {ek}, {block_idx[r['block']]}, {eid}, {count}, {ranges.index(range_of(r))} "
                f"FEEDER_PROTO_TEXT({c_str(ename)}, {c_str(r['unit'])}, {c_float(r['scale'])})}},\n")

    for table in TABLES:
        arr = "kInputRegisters" if table == "input" else "kHoldingRegisters"
        rows = []
        for r in sorted((r for r in s["registers"] if r["table"] == table), key=lambda r: r["address"]):
            # compact only after every staged row: kConfigFields' row indices are the same in both builds
            compact = r["count"] > 1 and not blocks_by_name[r["block"]]["staged"]
            if compact and any(q["address"] > r["address"] for q in s["registers"]
                               if q["table"] == table and blocks_by_name[q["block"]]["staged"]):
                raise SchemaError(f"register '{r['name']}': a compact array row before a staged register "
                                  "would shift kConfigFields' row indices in the firmware build")
            if compact:
                rows.append("#if defined(FEEDER_PROTO_NO_NAMES)\n")
                rows.append(row_text(r, r["address"], r["name"], r["count"]))
                rows.append("#else\n")
            for ename, addr in elements(r):
                rows.append(row_text(r, addr, ename, 1))
            if compact:
                rows.append("#endif\n")
        o.append(f"constexpr RegisterInfo {arr}[] = {{\n" + "".join(rows) + "};\n")
        o.append(f"constexpr size_t {arr[:-9]}Count = sizeof({arr}) / sizeof({arr}[0]);\n\n".replace("kInputCount", "kInputRegisterCount").replace("kHoldingCount", "kHoldingRegisterCount"))
    o.append("""// ---- lookups (binary search over the sorted tables) ----
constexpr const RegisterInfo* find_in(const RegisterInfo* t, size_t n, uint16_t addr, bool containing) {
    size_t lo = 0, hi = n;
    while (lo < hi) {
        const size_t mid = lo + (hi - lo) / 2;
        if (t[mid].address + t[mid].words * t[mid].count <= addr) lo = mid + 1;
        else hi = mid;
    }
    if (lo == n || t[lo].address > addr) return nullptr;
    return (containing || (addr - t[lo].address) % t[lo].words == 0) ? &t[lo] : nullptr;
}
""")
    o.append("""// The register that starts at addr, or nullptr.
constexpr const RegisterInfo* find_input(uint16_t addr) { return find_in(kInputRegisters, kInputRegisterCount, addr, false); }
constexpr const RegisterInfo* find_holding(uint16_t addr) { return find_in(kHoldingRegisters, kHoldingRegisterCount, addr, false); }
// The register that holds addr (also the second word of a 32-bit value), or nullptr.
constexpr const RegisterInfo* covering_input(uint16_t addr) { return find_in(kInputRegisters, kInputRegisterCount, addr, true); }
constexpr const RegisterInfo* covering_holding(uint16_t addr) { return find_in(kHoldingRegisters, kHoldingRegisterCount, addr, true); }
constexpr const RegisterInfo* find_register(uint8_t table, uint16_t addr) {
    return table == kInput ? find_input(addr) : find_holding(addr);
}

// ---- request checks: the exception code a slave answers a request with, kExNone when legal ----
// Reads (FC 0x03 holding, FC 0x04 input): every address mapped, no 32-bit value cut in two.
// Write-only registers read as 0 so a block can be read back in one request.
constexpr uint8_t check_read(uint8_t table, uint16_t first, uint16_t quantity) {
    if (quantity == 0 || quantity > kMaxReadWords) return kExIllegalDataAddress;
    uint32_t a = first;
    const uint32_t end = static_cast<uint32_t>(first) + quantity;
    if (end > 0x10000u) return kExIllegalDataAddress;
    while (a < end) {
        const RegisterInfo* r = find_register(table, static_cast<uint16_t>(a));
        if (r == nullptr) return kExIllegalDataAddress;
        a += r->words;
    }
    return a == end ? kExNone : kExIllegalDataAddress;
}
// Writes (FC 0x06 arrives as quantity 1, FC 0x10 as its quantity: RegisterBank::write_holding
// cannot tell them apart and need not): every register writable, 32-bit values whole (so FC 0x06
// never carries half of one), an atomic block whole.
constexpr uint8_t check_write(uint16_t first, uint16_t quantity) {
    if (quantity == 0 || quantity > kMaxWriteWords) return kExIllegalDataAddress;
    uint32_t a = first;
    const uint32_t end = static_cast<uint32_t>(first) + quantity;
    if (end > 0x10000u) return kExIllegalDataAddress;
    while (a < end) {
        const RegisterInfo* r = find_holding(static_cast<uint16_t>(a));
        if (r == nullptr || (r->access & kWrite) == 0) return kExIllegalDataAddress;
        const BlockInfo& b = kBlocks[r->block];
        if ((b.flags & kAtomic) != 0 && !(first <= b.first && end >= static_cast<uint32_t>(b.first) + b.words)) {
            return kExIllegalDataAddress;  // an atomic block is written whole or not at all
        }
        a += r->words;
    }
    return a == end ? kExNone : kExIllegalDataAddress;
}
// Only the broadcast blocks are acted on when the request came to address 0.
constexpr bool broadcast_allowed(uint16_t first) {
    const RegisterInfo* r = find_holding(first);
    return r != nullptr && (kBlocks[r->block].flags & kBroadcast) != 0;
}

// ---- values ----
constexpr uint32_t join32(uint16_t hi, uint16_t lo) { return (static_cast<uint32_t>(hi) << 16) | lo; }
constexpr uint16_t high16(uint32_t v) { return static_cast<uint16_t>(v >> 16); }
constexpr uint16_t low16(uint32_t v) { return static_cast<uint16_t>(v & 0xFFFFu); }
inline float f32_from_bits(uint32_t b) { float f; __builtin_memcpy(&f, &b, sizeof f); return f; }
inline uint32_t f32_to_bits(float f) { uint32_t b; __builtin_memcpy(&b, &f, sizeof b); return b; }
// The raw integer of an integer register from its words (high word first).
constexpr int64_t raw_value(const RegisterInfo& r, const uint16_t* w) {
    switch (r.type) {
    case kU16: return w[0];
    case kI16: return static_cast<int16_t>(w[0]);
    case kU32: return join32(w[0], w[1]);
    case kI32: return static_cast<int32_t>(join32(w[0], w[1]));
    default: return 0;
    }
}
// The range of an integer register as raw values (0 for an f32 register).
constexpr int64_t bound_raw(const RegisterInfo& r, uint32_t b) {
    return r.type == kF32 ? 0 : (r.type == kI16 || r.type == kI32) ? static_cast<int64_t>(static_cast<int32_t>(b)) : static_cast<int64_t>(b);
}
constexpr int64_t min_raw(const RegisterInfo& r) { return bound_raw(r, kRanges[r.range].lo); }
constexpr int64_t max_raw(const RegisterInfo& r) { return bound_raw(r, kRanges[r.range].hi); }
// The range of an f32 register, in its unit (meaningless for an integer register).
inline float min_f(const RegisterInfo& r) { return f32_from_bits(kRanges[r.range].lo); }
inline float max_f(const RegisterInfo& r) { return f32_from_bits(kRanges[r.range].hi); }
// Range (and enumeration) check of the words written to register r: false = exception 03.
inline bool valid_value(const RegisterInfo& r, const uint16_t* w) {
    if (r.type == kF32) {
        const float f = f32_from_bits(join32(w[0], w[1]));
        return f == f && f >= min_f(r) && f <= max_f(r);  // f == f: not NaN; the range excludes inf
    }
    const int64_t v = raw_value(r, w);
    if (v < min_raw(r) || v > max_raw(r)) return false;
    return r.enum_kind == 0 || enum_valid(r.enum_id, static_cast<uint32_t>(v));
}
// CRC-16/MODBUS (poly 0xA001 reflected, init 0xFFFF) over words, high byte first; chain blocks
// by passing the previous result. The configuration commit uses it over the staged blocks
// (kStaged) in address order.
constexpr uint16_t crc16_modbus(const uint16_t* w, size_t n, uint16_t crc = 0xFFFFu) {
    for (size_t i = 0; i < n; ++i) {
        const uint8_t bytes[2] = {static_cast<uint8_t>(w[i] >> 8), static_cast<uint8_t>(w[i] & 0xFFu)};
        for (uint8_t b : bytes) {
            crc = static_cast<uint16_t>(crc ^ b);
            for (int k = 0; k < 8; ++k) crc = (crc & 1u) ? static_cast<uint16_t>((crc >> 1) ^ 0xA001u) : static_cast<uint16_t>(crc >> 1);
        }
    }
    return crc;
}

}  // namespace proto
}  // namespace feeder
""")
    return "".join(o)


# ------------------------------------------------------------------------------------------
# feeder/proto/codec.hpp (gateway and host simulator)
# ------------------------------------------------------------------------------------------
def field_ctype(r):
    if r["type"] == "f32":
        base = "float"
    elif r["scale"] != 1:
        base = "double"  # engineering value; raw = round(value / scale)
    else:
        base = TYPES[r["type"]][4]
    return f"std::array<{base}, {r['count']}>" if r["count"] > 1 else base


def gen_codec(s):
    o = [HEADER,
         "// Gateway-side codec: one struct per register block, encoded to / decoded from the block's words.\n",
         "// Host C++; the range and enumeration checks are the ones the firmware applies.\n",
         "#pragma once\n#include <array>\n#include <cmath>\n#include <cstddef>\n#include <cstdint>\n\n",
         '#include "feeder/proto/registers.hpp"\n\n',
         "namespace feeder {\nnamespace proto {\n\n",
         """enum class CodecError : uint8_t { kOk = 0, kShort, kRange };

// Result of an encode/decode: which register was refused and why; true when kOk.
struct CodecResult {
    CodecError error = CodecError::kOk;
    uint16_t address = 0;
    const char* field = "";
    constexpr explicit operator bool() const { return error == CodecError::kOk; }
};

namespace detail {
inline CodecResult fail(CodecError e, uint16_t a, const char* f) { return CodecResult{e, a, f}; }
inline bool check_int(int64_t raw, int64_t lo, int64_t hi) { return raw >= lo && raw <= hi; }
inline bool check_f32(float v, float lo, float hi) { return std::isfinite(v) && v >= lo && v <= hi; }
inline void put(uint16_t* w, int words, int64_t raw) {
    const uint32_t u = static_cast<uint32_t>(raw);
    if (words == 1) { w[0] = static_cast<uint16_t>(u); }
    else { w[0] = high16(u); w[1] = low16(u); }
}
// scaled value -> raw; NaN/inf map outside every range so the check refuses them
inline int64_t to_raw(double v, double scale) {
    if (!std::isfinite(v)) return INT64_MIN;
    const double r = std::llround(v / scale);
    return (r > 9.0e18 || r < -9.0e18) ? INT64_MIN : static_cast<int64_t>(r);
}
}  // namespace detail

"""]
    for b in s["blocks"]:
        sname = camel(b["name"])
        o.append(f"// ---- {b['name']}: {b['table']} 0x{b['start']:04X}..0x{b['start'] + b['words'] - 1:04X}, {b['access']} ----\n")
        o.append(f"constexpr uint16_t k{sname}Address = 0x{b['start']:04X};\n")
        o.append(f"constexpr size_t k{sname}Words = {b['words']};\n")
        o.append(f"struct {sname} {{\n")
        for r in b["registers"]:
            d = r["default"]
            if d is not None and r["type"] != "f32":
                d = as_int(d, "", [])
            init = "{}"
            if d is not None:
                init = f"{{{c_float(d)}}}" if r["type"] == "f32" else (f"{{{d}}}" if r["scale"] == 1 else f"{{{d * r['scale']!r}}}")
            unit = f" [{r['unit']}]" if r["unit"] else ""
            o.append(f"    {field_ctype(r)} {r['field']}{init};  // {r['description']}{unit}\n")
        o.append("};\n")
        # encode
        o.append(f"inline CodecResult encode_{b['name']}(const {sname}& in, uint16_t* w, size_t n) {{\n")
        o.append(f"    if (n < k{sname}Words) return detail::fail(CodecError::kShort, k{sname}Address, \"\");\n")
        for r in b["registers"]:
            o.extend(codec_field(r, b, encode=True))
        o.append("    return CodecResult{};\n}\n")
        o.append(f"inline CodecResult decode_{b['name']}(const uint16_t* w, size_t n, {sname}& out) {{\n")
        o.append(f"    if (n < k{sname}Words) return detail::fail(CodecError::kShort, k{sname}Address, \"\");\n")
        for r in b["registers"]:
            o.extend(codec_field(r, b, encode=False))
        o.append("    return CodecResult{};\n}\n\n")
    ident = next((b for b in s["blocks"] if b["name"] == "identify"), None)
    if ident is not None:
        o.append("""// Identify check the bridge runs before it doses a unit: anything but kOk keeps the unit read-only.
enum class IdentifyCheck : uint8_t { kOk = 0, kVendor, kModel, kProtocolVersion, kSchemaHash, kUnitId };
inline IdentifyCheck check_identify(const Identify& id, uint16_t polled_address) {
    if (id.vendor != kVendorId) return IdentifyCheck::kVendor;
    if (id.model != kModelId) return IdentifyCheck::kModel;
    if (id.protocol_version != kSchemaVersion) return IdentifyCheck::kProtocolVersion;
    if (id.schema_hash != kSchemaHash) return IdentifyCheck::kSchemaHash;
    if (id.unit_id != polled_address) return IdentifyCheck::kUnitId;
    return IdentifyCheck::kOk;
}

""")
    staged = [b for b in s["blocks"] if b["staged"]]
    o.append("// CRC the configuration commit expects: CRC-16/MODBUS chained over the staged blocks' words,\n"
             "// in address order (" + ", ".join(b["name"] for b in staged) + ").\n")
    o.append("inline CodecResult config_crc(" + ", ".join(f"const {camel(b['name'])}& {b['name']}" for b in staged) + ", uint16_t& crc) {\n")
    o.append("    crc = 0xFFFFu;\n")
    for b in sorted(staged, key=lambda b: b["start"]):
        o.append(f"    {{\n        uint16_t w[k{camel(b['name'])}Words] = {{}};\n"
                 f"        const CodecResult r = encode_{b['name']}({b['name']}, w, k{camel(b['name'])}Words);\n"
                 f"        if (!r) return r;\n        crc = crc16_modbus(w, k{camel(b['name'])}Words, crc);\n    }}\n")
    o.append("    return CodecResult{};\n}\n\n}  // namespace proto\n}  // namespace feeder\n")
    return "".join(o)


def codec_field(r, b, encode):
    out = []
    arr = r["count"] > 1
    ew = r["elem_words"]
    off = r["address"] - b["start"]
    name = c_str(r["name"])
    ind = "        " if arr else "    "
    if arr:
        out.append(f"    for (size_t i = 0; i < {r['count']}; ++i) {{\n")
        ref = f"{'in' if encode else 'out'}.{r['field']}[i]"
        woff = f"w + {off} + i * {ew}"
        addr = f"static_cast<uint16_t>(0x{r['address']:04X} + i * {ew})"
    else:
        ref = f"{'in' if encode else 'out'}.{r['field']}"
        woff = f"w + {off}"
        addr = f"0x{r['address']:04X}"
    if r["type"] == "f32":
        lo, hi = c_float(r["min"]), c_float(r["max"])
        if encode:
            out.append(f"{ind}if (!detail::check_f32({ref}, {lo}, {hi})) return detail::fail(CodecError::kRange, {addr}, {name});\n")
            out.append(f"{ind}detail::put({woff}, 2, f32_to_bits({ref}));\n")
        else:
            out.append(f"{ind}{{\n{ind}    const float v = f32_from_bits(join32(({woff})[0], ({woff})[1]));\n")
            out.append(f"{ind}    if (!detail::check_f32(v, {lo}, {hi})) return detail::fail(CodecError::kRange, {addr}, {name});\n")
            out.append(f"{ind}    {ref} = v;\n{ind}}}\n")
    else:
        lo, hi = c_int64(r["min"]), c_int64(r["max"])
        enum_chk = ""
        if r["enum"]:
            enum_chk = f" || !{r['enum']}::valid(static_cast<uint32_t>(raw))"
        ctype = TYPES[r["type"]][4]
        if encode:
            src = f"detail::to_raw({ref}, {r['scale']!r})" if r["scale"] != 1 else f"static_cast<int64_t>({ref})"
            out.append(f"{ind}{{\n{ind}    const int64_t raw = {src};\n")
            out.append(f"{ind}    if (!detail::check_int(raw, {lo}, {hi}){enum_chk}) return detail::fail(CodecError::kRange, {addr}, {name});\n")
            out.append(f"{ind}    detail::put({woff}, {ew}, raw);\n{ind}}}\n")
        else:
            get = {"u16": f"({woff})[0]", "i16": f"static_cast<int16_t>(({woff})[0])",
                   "u32": f"join32(({woff})[0], ({woff})[1])",
                   "i32": f"static_cast<int32_t>(join32(({woff})[0], ({woff})[1]))"}[r["type"]]
            out.append(f"{ind}{{\n{ind}    const int64_t raw = {get};\n")
            out.append(f"{ind}    if (!detail::check_int(raw, {lo}, {hi}){enum_chk}) return detail::fail(CodecError::kRange, {addr}, {name});\n")
            if r["scale"] != 1:
                out.append(f"{ind}    {ref} = static_cast<double>(raw) * {r['scale']!r};\n{ind}}}\n")
            else:
                out.append(f"{ind}    {ref} = static_cast<{ctype}>(raw);\n{ind}}}\n")
    if arr:
        out.append("    }\n")
    return out


# ------------------------------------------------------------------------------------------
# feeder.idl
# ------------------------------------------------------------------------------------------
def gen_idl(s, h):
    o = ["// GENERATED by protocol/generate.py from protocol/feeder-registers.json. Do not edit: change the schema.\n",
         "// DDS topics of the Modbus-to-DDS bridge; fields taken from registers carry their engineering units.\n",
         f"// schema {s['name']} version {s['version']} hash 0x{h:08X}\n\n",
         "module feeder {\n\n",
         f"  const unsigned short SCHEMA_VERSION = {s['version']};\n",
         f"  const unsigned long SCHEMA_HASH = 0x{h:08X};\n\n"]
    for e in s["enums"].values():
        if e["kind"] == "values":
            o.append(f"  // {e['name']}: {e['description']} " + ", ".join(
                f"{v['value'] if v['value'] < 256 else hex(v['value'])} = {v['name']}" for v in e["values"]) + "\n")
        else:
            o.append(f"  // {e['name']} (bits): {e['description']} " + ", ".join(f"bit {v['value']} = {v['name']}" for v in e["values"]) + "\n")
    for e in s["topic_enums"].values():
        o.append(f"  // {e['name']} (topic field): {e['description']} " + ", ".join(
            f"{v['value']} = {v['name']}" for v in e["values"]) + "\n")
    o.append("\n")
    for t in s["topics"]:
        o.append(f"  // {t['why']}\n" if t["why"] else "")
        o.append(f"  @{t['extensibility']}\n  struct {t['name']} {{\n")
        for f in t["fields"]:
            if f["local"]:
                continue  # the gateway's struct only
            key = "@key " if f["key"] else ""
            note = f["description"]
            r = f.get("register")
            if r is not None:
                unit = f" [{r['unit']}]" if r["unit"] else ""
                enum = f" ({r['enum']})" if r["enum"] else ""
                note = f"{note}{unit}{enum}; register {r['name']} 0x{r['address']:04X}"
            elif f.get("enum"):
                note = f"{note} ({f['enum']})"
            dim = f"[{f['array']}]" if f.get("array") else ""
            o.append(f"    {key}{f['idl']} {f['name']}{dim};  // {note}\n")
        o.append("  };\n\n")
    o.append("};\n")
    return "".join(o)


# ------------------------------------------------------------------------------------------
# register-map.md
# ------------------------------------------------------------------------------------------
def md_cell(x):
    return str(x).replace("|", "\\|").replace("\n", " ")


def gen_markdown(s, h):
    staged = [b for b in s["blocks"] if b["staged"]]
    o = [f"<!-- GENERATED by protocol/generate.py from protocol/feeder-registers.json. Do not edit: change the schema. -->\n",
         f"# {s['title']}\n\n",
         f"Schema `{s['name']}` version **{s['version']}**, hash **0x{h:08X}**.\n\n",
         "## Conventions\n\n",
         "- Modbus RTU on RS-485. Function codes: 0x03 read holding, 0x04 read input, 0x06 write single, "
         "0x08 diagnostics (sub-function 0, echo), 0x10 write multiple. "
         "Addresses are PDU addresses (0-based), in hex and decimal.\n",
         "- **32-bit values** (u32, i32, f32 IEEE-754 single) take two registers, **high word first** (the high 16 bits at "
         "the lower address); bytes within a register are big-endian, as always in Modbus. Example: u32 0x12345678 at "
         "address A is 0x1234 in A and 0x5678 in A+1. A request must not start or end inside a 32-bit value.\n",
         "- **value = raw × scale**, in the unit given. Ranges: raw integers (engineering value in brackets when scaled); "
         "f32 ranges are engineering values, and NaN or infinity is always refused.\n",
         "- Access: R read-only, W write-only (reads as 0), RW read-write. Input registers are read-only.\n",
         f"- One request carries at most {s['max_read']} registers (read) or {s['max_write']} (write); every block fits in one.\n",
         "- Every address in a request must be mapped; the gaps between blocks are reserved for growth and answer exception 02.\n\n",
         "## Exception responses\n\n| code | name | answered when |\n|---|---|---|\n"]
    for code, name, why in EXCEPTIONS:
        o.append(f"| 0x{code:02X} | {name} | {md_cell(why)} |\n")
    o.append("\n## Identify first\n\n"
             "The bridge reads the `identify` block before anything else and compares `id_vendor` with "
             f"0x{next(c['value'] for c in s['constants'] if c['name'] == 'vendor_id'):04X}, `id_model`, `id_protocol_version` with "
             f"{s['version']}, `id_schema_hash` with 0x{h:08X} and `id_unit_id` with the address it polled. On any mismatch it "
             "publishes the unit as incompatible and never sends it a dose or a configuration; it keeps reading live state only "
             "if the protocol version matches.\n\n")
    o.append("## Configuration commit\n\n"
             "The configuration (" + ", ".join(f"`{b['name']}`" for b in staged) + ") is **staged**: writes change a RAM copy, "
             "reads return that copy, and the dispenser keeps running on the active copy. To apply:\n\n"
             "1. write the staged blocks (FC 0x10, each block in one or more writes; every value is range-checked, exception 03);\n"
             "2. compute CRC-16/MODBUS (poly 0xA001 reflected, init 0xFFFF, each register high byte first) over the words of "
             "all staged blocks in address order, as they should now be;\n"
             "3. write `cfg_crc` and `cfg_command` = commit (0x5A01) in **one** FC 0x10.\n\n"
             "The unit compares the CRC with the one of its staged image, validates the set as a whole (the estimator and "
             "controllers must accept it), writes it to flash (two pages, alternating, each with its generation and CRC, "
             "so a power cut leaves the previous copy) and only then makes it active. A CRC mismatch answers exception 03, "
             "a running dose exception 06; `cfg_state` tells the outcome. A half-written calibration is therefore never "
             "used: the active copy only changes at a commit whose CRC covers the whole image. `cfg_command` = discard "
             "(0x5A02) copies the active set back into the staged registers.\n\n")
    o.append("## Dose command\n\n"
             "Write the whole `dose_command` block (0x2000, 7 registers: id, target, controller, flags, commit key 0x444F) in "
             "**one** FC 0x10; a partial write or FC 0x06 is refused (02 / 01) and nothing starts. Then read `dose_result`. "
             "The same dose id never doses twice: a retry after a lost answer gets `duplicate` and does nothing, so the "
             "bridge retries with the same id.\n\n"
             "## Windows: journal and samples\n\n"
             "The journal (last doses, kept in flash, survives resets) and the calibration sample buffer are read through a "
             "window: write the select register, then read the entry. Each entry "
             "carries its own sequence / sample number, so a shift between select and read is seen.\n\n"
             "## Broadcast (address 0)\n\n"
             "Only the broadcast blocks act on address 0 (`bc_stop_all` = 0x5AFE by FC 0x06: every unit stops its motor and "
             "ends its dose aborted/stopped; `bc_time_s` by FC 0x10: time sync, Unix seconds). Units never answer a "
             "broadcast; anything else sent to address 0 is ignored.\n\n")
    remote = [b for b in s["blocks"] if b["remote"]]
    o.append("## Through the bridge (remote blocks)\n\n"
             "The gateway reaches a unit's registers only through its bridge (topics `RegisterRequest` / `RegisterReply`), "
             "and only inside one **remote** block per request, with the function its table and access allow (input: "
             "FC 0x04; holding R: FC 0x03; W: FC 0x06/0x10; RW: all three). Remote: " +
             ", ".join(f"`{b['name']}`" for b in remote) + ". Everything else is refused by the bridge with a reason; "
             "in particular a dose goes only through `DoseCommandMsg`, which the bridge runs exactly once.\n\n")
    o.append("## Blocks\n\n| block | table | addresses | used / reserved | access | flags |\n|---|---|---|---|---|---|\n")
    for b in s["blocks"]:
        flags = ", ".join(f for f, on in (("atomic", b["atomic"]), ("staged", b["staged"]), ("broadcast", b["broadcast"]),
                                           ("remote", b["remote"])) if on)
        o.append(f"| [{b['name']}](#{b['name']}) | {b['table']} | 0x{b['start']:04X}..0x{b['start'] + b['size'] - 1:04X} "
                 f"| {b['words']} / {b['size']} | {b['access']} | {flags} |\n")
    o.append("\n")
    for b in s["blocks"]:
        fc = "FC 0x04" if b["table"] == "input" else {"R": "FC 0x03", "W": "FC 0x06/0x10", "RW": "FC 0x03/0x06/0x10"}[b["access"]]
        if b["atomic"]:
            fc = "FC 0x10, whole block" if b["table"] == "holding" else fc
        o.append(f"### {b['name']}\n\n{md_cell(b['description'])} ({b['table']} registers, {fc}.)\n\n")
        o.append("| address | dec | name | type | unit | scale | range | default | access | description |\n|---|---|---|---|---|---|---|---|---|---|\n")
        for r in b["registers"]:
            arr = f"[{r['count']}]" if r["count"] > 1 else ""
            end = f"..0x{r['address'] + r['words'] - 1:04X}" if r["words"] > 1 else ""
            desc = r["description"] + (f" (enum `{r['enum']}`)" if r["enum"] else "")
            d = "" if r["default"] is None else r["default"]
            o.append(f"| 0x{r['address']:04X}{end} | {r['address']} | `{r['name']}` | {r['type']}{arr} | {md_cell(r['unit'])} "
                     f"| {fmt_g(r['scale'])} | {md_cell(range_text(r))} | {d} | {r['access']} | {md_cell(desc)} |\n")
        o.append("\n")
    o.append("## Enumerations\n\n")
    for e in s["enums"].values():
        o.append(f"### {e['name']}\n\n{md_cell(e['description'])}\n\n| {'bit' if e['kind'] == 'bits' else 'value'} | name | meaning |\n|---|---|---|\n")
        for v in e["values"]:
            val = v["value"] if e["kind"] == "bits" else (f"0x{v['value']:04X}" if v["value"] > 255 else v["value"])
            o.append(f"| {val} | `{v['name']}` | {md_cell(v['description'])} |\n")
        o.append("\n")
    o.append("## DDS topics (feeder.idl)\n\n| topic | extensibility | key | why |\n|---|---|---|---|\n")
    for t in s["topics"]:
        keys = ", ".join(f["name"] for f in t["fields"] if f["key"]) or "-"
        o.append(f"| {t['name']} | @{t['extensibility']} | {keys} | {md_cell(t['why'])} |\n")
    o.append("\n## Schema hash\n\nThe first 32 bits (big-endian) of SHA-256 over the canonical register list: one line per register "
             "`table address(4 hex) name type count access scale(%.9g) min max unit` (f32 min/max as %.9g, empty unit as `-`), "
             "input before holding, by address; then `enum name kind value value-name` per enumeration value. Descriptions, "
             "defaults and topics are not part of it.\n")
    return "".join(o)


# ------------------------------------------------------------------------------------------
# feeder/bus/messages.hpp (gateway): the topics as plain C++ structs
# ------------------------------------------------------------------------------------------
def cpp_topics(s):
    return [t for t in s["topics"] if t["cpp"] is not None]


def gen_messages(s):
    o = [HEADER,
         "// The bridge's topics as the gateway's plain C++ structs (feeder.idl's topics, same fields, gateway types),\n",
         "// with a visitor over the fields that go on the wire; feeder/dds/topic_map.hpp maps them to the DDS types.\n",
         "#pragma once\n#include <array>\n#include <cstdint>\n#include <string>\n#include <type_traits>\n\n",
         '#include "feeder/proto/codec.hpp"\n\n',
         "namespace feeder::bus {\n\n"]
    if s["topic_enums"]:
        o.append("// Enumerations of topic fields (values of the fields that name them), with their names.\n")
    for e in s["topic_enums"].values():
        ty = "uint8_t" if max(v["value"] for v in e["values"]) <= 0xFF else "uint16_t"
        o.append(f"namespace {e['name']} {{  // {e['description']}\n")
        for v in e["values"]:
            note = f"  // {v['description']}" if v["description"] else ""
            o.append(f"constexpr {ty} k{camel(v['name'])} = {v['value']};{note}\n")
        cases = " ".join(f"case {v['value']}: return \"{v['name']}\";" for v in e["values"])
        o.append(f"constexpr const char* name(uint32_t v) {{ switch (v) {{ {cases} default: return nullptr; }} }}\n")
        o.append(f"}}  // namespace {e['name']}\n\n")
    for t in cpp_topics(s):
        c = t["cpp"]
        if c["description"]:
            o.append("".join(f"// {line}\n" for line in wrap(c["description"], 100)))
        o.append(f"// Topic {t['name']} of feeder.idl.\n")
        o.append(f"struct {c['struct']} {{\n")
        o.append(f"    static constexpr const char* kTopic = {c_str(t['name'])};\n")
        seen = set()
        for g in c["fields"]:
            if g["member"] is not None:
                if g["member"] in seen:
                    continue
                seen.add(g["member"])
                bname = next(b for b, m in c["nest"].items() if m == g["member"])
                o.append(f"    proto::{camel(bname)} {g['member']};  // registers of block {bname}\n")
                continue
            note = f"  // {g['description']}" if g["description"] else ""
            if g["local"]:
                note = f"  // (not on the wire) {g['description']}"
            o.append(f"    {g['type']} {g['path']}{g['init']};{note}\n")
        o.append("};\n")
        o.append(f"// Every field {t['name']} carries, by its IDL name, in IDL order: f(\"name\", member).\n")
        o.append(f"template <class M, class F>\nstd::enable_if_t<std::is_same_v<std::remove_const_t<M>, {c['struct']}>> "
                 f"visit_wire_fields(M& m, F&& f) {{\n")
        for g in c["fields"]:
            if not g["local"]:
                o.append(f"    f({c_str(g['topic_field'])}, m.{g['path']});\n")
        o.append("}\n\n")
    o.append("}  // namespace feeder::bus\n")
    return "".join(o)


def wrap(text, width):
    lines, cur = [], ""
    for w in text.split():
        if cur and len(cur) + 1 + len(w) > width:
            lines.append(cur)
            cur = w
        else:
            cur = f"{cur} {w}" if cur else w
    return lines + ([cur] if cur else [])


# ------------------------------------------------------------------------------------------
# feeder/dds/topic_map.hpp (gateway): struct <-> DDS sample, both directions
# ------------------------------------------------------------------------------------------
def topic_copy(g, to_wire):
    """One field's assignment in to_dds (to_wire) or from_dds: strings through put/get (cut to their bound),
    numbers cast to the receiving side's type."""
    wire, plain = f"s.{g['topic_field']}", f"m.{g['path']}"
    if g.get("array"):
        dst, src = (wire, plain) if to_wire else (plain, wire)
        return (f"    for (size_t i = 0; i < {g['array']}; ++i) {dst}[i] = static_cast<{IDL_C[g['idl']]}>({src}[i]);\n")
    if g["idl"].startswith("string"):
        return f"    put({wire}, {plain});\n" if to_wire else f"    {plain} = get({wire});\n"
    dst, src, ty = (wire, plain, IDL_C[g["idl"]]) if to_wire else (plain, wire, g["type"])
    return f"    {dst} = static_cast<{ty}>({src});\n"


def gen_topic_map(s):
    o = [HEADER,
         "// The gateway's topic structs (feeder/bus/messages.hpp) to and from the DDS samples of feeder.idl's C types.\n",
         "// Host C++ over Cyclone DDS's generated feeder.h; bounded strings are cut to their bound.\n",
         "#pragma once\n#include <cstddef>\n#include <cstdint>\n#include <string>\n\n",
         '#include "feeder.h"\n#include "feeder/bus/messages.hpp"\n#include "feeder/dds/strings.hpp"\n\n',
         "namespace feeder::dds {\n\n"]
    for t in cpp_topics(s):
        c = t["cpp"]
        dt = f"feeder_{t['name']}"
        wire = [g for g in c["fields"] if not g["local"]]
        local = ", ".join(g["path"] for g in c["fields"] if g["local"]) or "none"
        o.append(f"inline {dt} to_dds(const bus::{c['struct']}& m) {{\n    {dt} s{{}};\n")
        o.extend(topic_copy(g, True) for g in wire)
        o.append("    return s;\n}\n")
        o.append(f"// Fields not on the wire ({local}) keep their defaults.\n")
        o.append(f"inline bus::{c['struct']} from_dds(const {dt}& s) {{\n    bus::{c['struct']} m;\n")
        o.extend(topic_copy(g, False) for g in wire)
        o.append("    return m;\n}\n\n")
    o.append("}  // namespace feeder::dds\n")
    return "".join(o)


# ------------------------------------------------------------------------------------------
# feeder/proto/config_image.hpp (firmware): the staged configuration image <-> AppConfig
# ------------------------------------------------------------------------------------------
def staged_layout(s):
    """The staged blocks' used words, in address order, as one image: (block, register, first word)."""
    out, off = [], 0
    for b in sorted((b for b in s["blocks"] if b["staged"]), key=lambda b: b["start"]):
        for r in b["registers"]:
            out.append((b, r, off + r["address"] - b["start"]))
        off += b["words"]
    return out, off


def app_root(path):
    return path.split(".")[0] if path is not None else "image_only"


def gen_config_image(s):
    layout, words = staged_layout(s)
    holding = sorted((e for r in s["registers"] if r["table"] == "holding" for e in elements(r)), key=lambda e: e[1])
    row_of = {addr: i for i, (_, addr) in enumerate(holding)}
    # ConfigField keeps a row index and an image word in a byte each: only the staged rows (which
    # come before the windows and arrays at higher addresses) must fit, not the whole table
    staged_rows = [row_of[addr] for _, r, _ in layout for _, addr in elements(r)]
    if (staged_rows and max(staged_rows) > 255) or words > 255:
        raise SchemaError("config image: a staged row past 255 or more than 255 image words; widen ConfigField")
    roots = []
    for _, r, _ in layout:
        root = app_root(r["app"])
        if root not in roots:
            roots.append(root)
    if len(roots) > 15:
        raise SchemaError("config image: more than 15 roots")
    scales = [1]
    for _, r, _ in layout:
        if r["app_scale"] not in scales:
            scales.append(r["app_scale"])

    def root_type(root):
        return "ConfigImageOnly" if root == "image_only" else f"Root{camel(root)}"

    o = [HEADER,
         "// The staged configuration image (the staged blocks' words in address order) to and from the firmware's\n",
         "// AppConfig: which field each register configures, in what unit, as a table in flash, and its encode/decode.\n",
         "// Freestanding (no heap, float only); the firmware's register bank is its user.\n",
         "#pragma once\n#include <math.h>\n#include <stddef.h>\n#include <stdint.h>\n\n#include <type_traits>\n\n",
         '#include "feeder/app.hpp"\n#include "feeder/proto/registers.hpp"\n\n',
         "namespace feeder {\nnamespace proto {\n\n",
         f"constexpr uint16_t kConfigImageWords = {words};\n",
         "// The staged blocks in address order: the image is their words, one block after the other.\n",
         "constexpr uint8_t kConfigImageBlocks[] = {" +
         ", ".join(f"kBlock{camel(b['name'])}" for b in sorted((b for b in s["blocks"] if b["staged"]),
                                                                key=lambda b: b["start"])) + "};\n",
         """// Word in the image of an address in a staged block (0 for any other address: callers pass staged ones).
constexpr uint16_t config_image_word(uint16_t addr) {
    uint16_t off = 0;
    for (uint8_t b : kConfigImageBlocks) {
        const BlockInfo& bi = kBlocks[b];
        if (addr >= bi.first && addr < bi.first + bi.words) return static_cast<uint16_t>(off + (addr - bi.first));
        off = static_cast<uint16_t>(off + bi.words);
    }
    return 0;
}
""",
         "// Word of each staged register in the image (array registers: the first element).\n"]
    for _, r, off in layout:
        o.append(f"constexpr uint16_t kImg{camel(r['name'])} = {off};\n")
    o.append("\n// The staged registers AppConfig does not hold (\"app\": null): kept in the image only.\n")
    o.append("struct ConfigImageOnly {\n")
    for _, r, _ in layout:
        if r["app"] is None:
            d = r["default"]
            init = "{}" if d is None else (f"{{{c_float(d)}}}" if r["type"] == "f32" else f"{{{as_int(d, '', [])}}}")
            unit = f" [{r['unit']}]" if r["unit"] else ""
            o.append(f"    {field_ctype(r)} {r['field']}{init};  // {r['description']}{unit}\n")
    o.append("};\n\n")
    o.append("// The roots' types, and a null pointer to one for the decltype of a member.\n")
    for x in roots:
        if x != "image_only":
            o.append(f"using Root{camel(x)} = decltype(AppConfig::{x});\n")
    o.append("template <class T>\nconstexpr T* kNil = nullptr;\n")
    o.append("// Where a field lives: the AppConfig member it is under, or ConfigImageOnly.\n")
    o.append("enum ConfigRoot : uint8_t { " + ", ".join(f"kRoot{camel(x)} = {i}" for i, x in enumerate(roots)) +
             f", kConfigRoots = {len(roots)} }};\n")
    o.append("""// The firmware field's C++ type, taken from the struct itself (a type the table cannot carry fails below).
enum AppKind : uint8_t { kAppFloat = 1, kAppI16, kAppU16, kAppI32, kAppBool, kAppU8 };
template <class T>
constexpr uint8_t app_kind() {
    using U = typename std::remove_cv<typename std::remove_reference<T>::type>::type;
    return std::is_same<U, float>::value ? kAppFloat
         : std::is_same<U, int16_t>::value ? kAppI16
         : std::is_same<U, uint16_t>::value ? kAppU16
         : std::is_same<U, int32_t>::value ? kAppI32
         : std::is_same<U, bool>::value ? kAppBool
         : (std::is_enum<U>::value && sizeof(U) == 1) ? kAppU8
         : 0;
}

// firmware value = wire value x to_app; wire = round(firmware x to_wire) (both written out: 1 / to_app
// in float is not always to_wire).
struct ConfigScale {
    float to_app, to_wire;
};
""")
    pairs = ", ".join(f"{{{c_float(x)}, {c_float(1.0 / x)}}}" for x in scales)
    o.append(f"constexpr ConfigScale kConfigScales[] = {{{pairs}}};\n\n")
    o.append("""// One row per register element of the staged blocks, in image order.
struct ConfigField {
    uint16_t offset;       // bytes from the start of the root to the field
    // bytes between the copies of an array of structs ("[*]"), 0 for one; 8 bits keep the row at
    // 8 B (188 B less flash than 16): a struct over 255 B fails to compile here (narrowing)
    uint8_t stride;
    uint8_t image;         // word in the image
    uint8_t reg;           // row in kHoldingRegisters: type, words, range
    uint8_t root_kind;     // ConfigRoot | AppKind << 4
    uint8_t copies_from;   // copies decode writes | copy encode reads << 4
    uint8_t scale;         // index in kConfigScales
};

""")
    rows, checks = [], []
    for _, r, off in layout:
        root = app_root(r["app"])
        rt = root_type(root)
        if r["app"] is None:
            member, star = r["field"], None
        else:
            rest = r["app"].split(".", 1)
            if len(rest) == 1:
                member, star = None, None
            else:
                member = rest[1]
                star = member.split("[*]")[0] if "[*]" in member else None
        scaled = f" x {fmt_g(r['app_scale'])}" if r["app_scale"] != 1 else ""
        for i, (_, addr) in enumerate(elements(r)):
            if member is None:
                desig, off_expr = None, "0"
            else:
                desig = member.replace("[*]", "[0]") + (f"[{i}]" if r["count"] > 1 else "")
                off_expr = f"offsetof({rt}, {desig})"
            obj = f"kNil<{rt}>"
            kind = f"app_kind<{rt}>()" if desig is None else f"app_kind<decltype({obj}->{desig})>()"
            if star is not None:
                stride = f"sizeof({obj}->{star}[0])"
                copies = f"sizeof({obj}->{star}) / {stride}"
            else:
                stride, copies = "0", "1"
            rows.append(f"    // {r['name']}{f'[{i}]' if r['count'] > 1 else ''} -> {r['app'] or 'image_only.' + r['field']}"
                        f"{scaled}\n"
                        f"    {{{off_expr}, {stride}, {off + i * r['elem_words']}, {row_of[addr]},\n"
                        f"     kRoot{camel(root)} | {kind} << 4, "
                        f"({copies}) | {r['app_from']} << 4, {scales.index(r['app_scale'])}}},\n")
        if r["count"] > 1 and member is not None:
            arr = member.replace("[*]", "[0]")
            checks.append(f"static_assert(sizeof(kNil<{rt}>->{arr}) == {r['count']} * sizeof(kNil<{rt}>->{arr}[0]), "
                          f"\"{r['name']}: {r['count']} registers for {r['app']}\");\n")
    o.append("constexpr ConfigField kConfigFields[] = {\n" + "".join(rows) + "};\n")
    o.append("constexpr size_t kConfigFieldCount = sizeof(kConfigFields) / sizeof(kConfigFields[0]);\n\n")
    o.append("// An array register and the firmware array it configures have the same length.\n" + "".join(checks))
    o.append("""
// Each row: a type the table carries; an f32 register holds a float as it is; a scaled value is a float;
// app_from is one of the copies; every image word is a row's, at its register's place in the staged blocks.
constexpr bool config_fields_valid() {
    uint16_t next = 0;
    for (size_t i = 0; i < kConfigFieldCount; ++i) {
        const ConfigField& f = kConfigFields[i];
        const RegisterInfo& r = kHoldingRegisters[f.reg];
        const uint8_t kind = static_cast<uint8_t>(f.root_kind >> 4);
        if (kind == 0 || (f.copies_from & 15) == 0 || (f.copies_from >> 4) >= (f.copies_from & 15)) return false;
        if (r.type == kF32 && (kind != kAppFloat || f.scale != 0)) return false;
        if (f.scale != 0 && kind != kAppFloat) return false;
        if (f.image != next || f.image != config_image_word(r.address)) return false;
        next = static_cast<uint16_t>(next + r.words);
    }
    return next == kConfigImageWords;
}
static_assert(config_fields_valid(), "config image table");

namespace detail {
// A float rounded to an integer, saturated to +-2e9 first so it fits a 32-bit long. lroundf,
// not llroundf: newlib's llroundf pulls libgcc's double-precision float -> int64 conversion.
inline int64_t config_round_sat(float v) {
    if (!(v >= -2.0e9f)) v = -2.0e9f;  // NaN too; the register's range clamps it next
    if (v > 2.0e9f) v = 2.0e9f;
    return static_cast<int64_t>(lroundf(v));
}
}  // namespace detail

// roots[ConfigRoot] -> image. Every value is clamped to its register's range (NaN to the low end),
// so an image is always valid on the wire. Arrays of structs: the copy app_from is encoded.
inline void encode_config(const void* const* roots, uint16_t* img) {
    __builtin_memset(img, 0, kConfigImageWords * sizeof(uint16_t));
    for (const ConfigField& f : kConfigFields) {
        const RegisterInfo& r = kHoldingRegisters[f.reg];
        const uint8_t* src = static_cast<const uint8_t*>(roots[f.root_kind & 15]) + f.offset + (f.copies_from >> 4) * f.stride;
        uint16_t* w = img + f.image;
        if (r.type == kF32) {
            float v;
            __builtin_memcpy(&v, src, sizeof v);
            if (!(v >= min_f(r))) v = min_f(r);
            if (v > max_f(r)) v = max_f(r);
            const uint32_t b = f32_to_bits(v);
            w[0] = high16(b);
            w[1] = low16(b);
            continue;
        }
        int64_t raw = 0;
        switch (f.root_kind >> 4) {
            case kAppFloat: {
                float v;
                __builtin_memcpy(&v, src, sizeof v);
                raw = detail::config_round_sat(v * kConfigScales[f.scale].to_wire);
                break;
            }
            case kAppI16: { int16_t v; __builtin_memcpy(&v, src, sizeof v); raw = v; break; }
            case kAppU16: { uint16_t v; __builtin_memcpy(&v, src, sizeof v); raw = v; break; }
            case kAppI32: { int32_t v; __builtin_memcpy(&v, src, sizeof v); raw = v; break; }
            case kAppBool: { bool v; __builtin_memcpy(&v, src, sizeof v); raw = v ? 1 : 0; break; }
            default: { uint8_t v; __builtin_memcpy(&v, src, sizeof v); raw = v; break; }
        }
        if (raw < min_raw(r)) raw = min_raw(r);
        if (raw > max_raw(r)) raw = max_raw(r);
        const uint32_t u = static_cast<uint32_t>(raw);
        if (r.words == 1) {
            w[0] = static_cast<uint16_t>(u);
        } else {
            w[0] = high16(u);
            w[1] = low16(u);
        }
    }
}

// image -> roots[ConfigRoot]; a null root is skipped, and nothing else in the roots changes. Arrays of
// structs: every copy gets the value.
inline void decode_config(const uint16_t* img, void* const* roots) {
    for (const ConfigField& f : kConfigFields) {
        if (roots[f.root_kind & 15] == nullptr) continue;
        const RegisterInfo& r = kHoldingRegisters[f.reg];
        const uint16_t* w = img + f.image;
        const uint8_t kind = static_cast<uint8_t>(f.root_kind >> 4);
        float fv = 0.0f;
        int64_t raw = 0;
        if (r.type == kF32) fv = f32_from_bits(join32(w[0], w[1]));
        else raw = raw_value(r, w);
        // through int32: a 16-bit or i32 raw value is exact in it, and int64 -> float is a libgcc call
        if (r.type != kF32 && kind == kAppFloat) fv = static_cast<float>(static_cast<int32_t>(raw)) * kConfigScales[f.scale].to_app;
        for (uint8_t c = 0; c < (f.copies_from & 15); ++c) {
            uint8_t* dst = static_cast<uint8_t*>(roots[f.root_kind & 15]) + f.offset + c * f.stride;
            switch (kind) {
                case kAppFloat: __builtin_memcpy(dst, &fv, sizeof fv); break;
                case kAppI16: { const int16_t v = static_cast<int16_t>(raw); __builtin_memcpy(dst, &v, sizeof v); break; }
                case kAppU16: { const uint16_t v = static_cast<uint16_t>(raw); __builtin_memcpy(dst, &v, sizeof v); break; }
                case kAppI32: { const int32_t v = static_cast<int32_t>(raw); __builtin_memcpy(dst, &v, sizeof v); break; }
                case kAppBool: { const bool v = raw != 0; __builtin_memcpy(dst, &v, sizeof v); break; }
                default: { const uint8_t v = static_cast<uint8_t>(raw); __builtin_memcpy(dst, &v, sizeof v); break; }
            }
        }
    }
}

""")
    params = ", ".join(f"const {root_type(x)}& {x}" for x in roots)
    o.append(f"// Typed: the firmware's configuration (and the image-only fields) -> image.\n")
    o.append(f"inline void encode_config({params}, uint16_t* img) {{\n")
    o.append("    const void* const roots[kConfigRoots] = {" + ", ".join(f"&{x}" for x in roots) + "};\n")
    o.append("    encode_config(roots, img);\n}\n")
    o.append("// Typed: image -> the AppConfig fields the schema carries (and, when given, the image-only fields).\n")
    o.append("inline void decode_config(const uint16_t* img, AppConfig& c, ConfigImageOnly* only = nullptr) {\n")
    targets = ", ".join("only" if x == "image_only" else f"&c.{x}" for x in roots)
    o.append(f"    void* const roots[kConfigRoots] = {{{targets}}};\n")
    o.append("    decode_config(img, roots);\n}\n\n")
    o.append("}  // namespace proto\n}  // namespace feeder\n")
    return "".join(o)


def write(path, text):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    try:
        with open(path, encoding="utf-8", newline="") as f:
            if f.read() == text:
                return  # unchanged: its time stays, so the build (restat) recompiles none of its users
    except OSError:
        pass
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8", newline="\n") as f:
        f.write(text)
    os.replace(tmp, path)  # a reader never sees half a file


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--schema", required=True)
    ap.add_argument("--out", help="output folder")
    ap.add_argument("--check", action="store_true", help="validate only; print version and hash")
    ap.add_argument("--canonical", action="store_true", help="print the canonical text the hash is taken over")
    a = ap.parse_args(argv)
    try:
        s = load(a.schema)
    except SchemaError as e:
        for line in str(e).splitlines():
            print(f"generate.py: {a.schema}: {line}", file=sys.stderr)
        return 1
    h = schema_hash(s)
    if a.canonical:
        sys.stdout.write(canonical(s))
        return 0
    if a.check or not a.out:
        if not a.check:
            ap.error("--out is required unless --check")
        print(f"{s['name']} version {s['version']} hash 0x{h:08X}: {len(s['registers'])} registers in {len(s['blocks'])} blocks")
        return 0
    write(os.path.join(a.out, "feeder", "proto", "registers.hpp"), gen_registers(s, h))
    write(os.path.join(a.out, "feeder", "proto", "codec.hpp"), gen_codec(s))
    write(os.path.join(a.out, "feeder.idl"), gen_idl(s, h))
    write(os.path.join(a.out, "register-map.md"), gen_markdown(s, h))
    write(os.path.join(a.out, "feeder", "bus", "messages.hpp"), gen_messages(s))
    write(os.path.join(a.out, "feeder", "dds", "topic_map.hpp"), gen_topic_map(s))
    write(os.path.join(a.out, "feeder", "proto", "config_image.hpp"), gen_config_image(s))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
