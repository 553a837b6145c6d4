//! The C header of the hardware boundary, `c/include/float_wire.h`, generated from the
//! Rust source of the wire types (`shared/src/wire/mod.rs` for the constants and the
//! stamp, `shared/src/wire/boundary.rs` for the four payloads): each `#[repr(C)]` struct
//! with its doc comments, fields and type name, the array sizes as the Rust constants,
//! and a `_Static_assert` of each size. `tests/driver.rs` keeps the committed header
//! equal to what this generates (`FLOAT_BLESS=1` rewrites it) and compiles a C program
//! on it that must agree with Rust on every offset and on golden bytes.

use std::fmt::Write as _;

/// One field: name, C type, array suffix (`[FLOAT_JOINTS]`), doc lines.
struct Field {
    name: String,
    ctype: String,
    dims: String,
    doc: Vec<String>,
}

/// One struct of the source: name, type name, doc lines, fields.
struct Struct {
    name: String,
    type_name: String,
    doc: Vec<String>,
    fields: Vec<Field>,
}

/// The C type and array suffix of a Rust field type (`[[f32; 4]; MAX_BULBS]` is
/// `float`, `[FLOAT_MAX_BULBS][4]`).
fn c_type(rust: &str) -> (String, String) {
    let t = rust.trim();
    if let Some(inner) = t.strip_prefix('[').and_then(|t| t.strip_suffix(']')) {
        let (elem, n) = inner.rsplit_once(';').expect("an array type has a length");
        let n = n.trim();
        let n = if n.chars().all(|c| c.is_ascii_digit()) {
            n.to_string()
        } else {
            format!("FLOAT_{n}")
        };
        let (c, dims) = c_type(elem);
        return (c, format!("[{n}]{dims}"));
    }
    let c = match t {
        "u8" => "uint8_t",
        "u16" => "uint16_t",
        "u32" => "uint32_t",
        "u64" => "uint64_t",
        "i32" => "int32_t",
        "i64" => "int64_t",
        "f32" => "float",
        "f64" => "double",
        other => return (format!("float_{other}"), String::new()),
    };
    (c.to_string(), String::new())
}

/// The `#[repr(C)]` structs with a type name in `src`, in source order.
fn structs(src: &str) -> Vec<Struct> {
    let mut out = Vec::new();
    let mut doc: Vec<String> = Vec::new();
    let mut type_name = String::new();
    let mut cur: Option<Struct> = None;
    for line in src.lines() {
        let l = line.trim();
        if let Some(d) = l.strip_prefix("///") {
            doc.push(d.trim().to_string());
            continue;
        }
        if let Some(s) = cur.as_mut() {
            if l == "}" {
                out.push(cur.take().unwrap());
            } else if let Some(f) = l.strip_prefix("pub ") {
                let (name, ty) = f.split_once(':').expect("a field has a type");
                let (ctype, dims) = c_type(ty.trim_end_matches(','));
                s.fields.push(Field {
                    name: name.trim().to_string(),
                    ctype,
                    dims,
                    doc: std::mem::take(&mut doc),
                });
            } else if !l.starts_with("#[") {
                doc.clear();
            }
            continue;
        }
        if let Some(t) = l
            .strip_prefix("#[type_name(\"")
            .and_then(|t| t.strip_suffix("\")]"))
        {
            type_name = t.to_string();
        } else if let Some(n) = l
            .strip_prefix("pub struct ")
            .and_then(|n| n.strip_suffix(" {"))
        {
            if !type_name.is_empty() {
                cur = Some(Struct {
                    name: n.to_string(),
                    type_name: std::mem::take(&mut type_name),
                    doc: std::mem::take(&mut doc),
                    fields: Vec::new(),
                });
            }
        } else if !(l.starts_with("#[") || l.starts_with("#![") || l.ends_with(',') || l == ")]") {
            // A derive list spans lines ending in `,` and `)]`: the doc before it stays.
            doc.clear();
            type_name.clear();
        }
    }
    out
}

/// The values of `pub const NAME: TY = VALUE;` in `src` for the names asked (string
/// values without their quotes).
fn constants(src: &str, ty: &str, names: &[&str]) -> Vec<(String, String)> {
    names
        .iter()
        .map(|n| {
            let key = format!("pub const {n}: {ty} = ");
            let v = src
                .lines()
                .find_map(|l| l.trim().strip_prefix(&key)?.strip_suffix(';'))
                .unwrap_or_else(|| panic!("constant {n} in wire/mod.rs"));
            (n.to_string(), v.trim_matches('"').to_string())
        })
        .collect()
}

fn comment(out: &mut String, indent: &str, doc: &[String]) {
    if doc.is_empty() {
        return;
    }
    let _ = writeln!(out, "{indent}/**");
    for d in doc {
        // Rust's intra-doc links read as plain code in C.
        let d = d.replace("[`", "`").replace("`]", "`");
        let _ = writeln!(out, "{indent} * {d}");
    }
    let _ = writeln!(out, "{indent} */");
}

/// The header, from the text of `wire/mod.rs` and `wire/boundary.rs`; `size_of` gives
/// each struct's size in bytes (asserted by the C compiler), `qos` the boundary
/// services' subscriber buffer and history.
pub fn generate(
    mod_rs: &str,
    boundary_rs: &str,
    size_of: &dyn Fn(&str) -> usize,
    qos: (usize, usize),
) -> String {
    let mut all: Vec<Struct> = structs(mod_rs)
        .into_iter()
        .filter(|s| s.name == "Stamp")
        .collect();
    all.extend(structs(boundary_rs));
    let mut h = String::new();
    h += "/*\n * float_wire.h: the FLOAT rig's hardware boundary, for drivers in C.\n *\n";
    h += " * Generated from shared/src/wire/mod.rs and shared/src/wire/boundary.rs by\n";
    h += " * tests/cheader.rs (`FLOAT_BLESS=1 cargo test --test driver` rewrites it; the test\n";
    h += " * fails while it differs). Do not edit.\n *\n";
    h += " * Each struct is the #[repr(C)] payload of the same name; open its iceoryx2 service\n";
    h += " * with the type name FLOAT_<NAME>_TYPE_NAME, its size and alignment. Publish the\n";
    h += " * encoder frame, then the PSD frame, of tick k with stamp.tick = k, each publish\n";
    h += " * followed by a notify on \"<service>.ready\"; apply the commands whose stamp.tick\n";
    h += " * is k. Subscriber buffer 64, history 0, safe overflow.\n */\n\n";
    h += "#ifndef FLOAT_WIRE_H\n#define FLOAT_WIRE_H\n\n#include <stdint.h>\n\n";
    for (n, v) in constants(mod_rs, "usize", &["MAX_BULBS", "JOINTS", "NOZZLES"]) {
        let _ = writeln!(h, "#define FLOAT_{n} {v}");
    }
    h += "\n";
    for (n, v) in constants(
        mod_rs,
        "&str",
        &["HW_PSD", "HW_ENCODERS", "HW_VALVES", "HW_SERVOS"],
    ) {
        let _ = writeln!(h, "#define FLOAT_SERVICE_{n} \"{v}\"");
    }
    let _ = writeln!(
        h,
        "#define FLOAT_SUBSCRIBER_BUFFER {}\n#define FLOAT_HISTORY {}\n",
        qos.0, qos.1
    );
    for s in &all {
        comment(&mut h, "", &s.doc);
        let _ = writeln!(h, "typedef struct float_{} {{", s.name);
        for f in &s.fields {
            comment(&mut h, "    ", &f.doc);
            let _ = writeln!(h, "    {} {}{};", f.ctype, f.name, f.dims);
        }
        let _ = writeln!(h, "}} float_{};\n", s.name);
        let upper = s.name.to_uppercase();
        let _ = writeln!(
            h,
            "#define FLOAT_{upper}_TYPE_NAME \"{}\"\n_Static_assert(sizeof(float_{}) == {}, \
             \"float_{} differs from the Rust layout\");\n",
            s.type_name,
            s.name,
            size_of(&s.name),
            s.name
        );
    }
    h += "#endif /* FLOAT_WIRE_H */\n";
    h
}
