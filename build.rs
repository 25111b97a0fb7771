//! Build script: generates the Rust wire types for every ROS 2 message in `msg/`.
//!
//! # Why a hand-written generator
//!
//! Checked on the docs index (Dec 2026; `cargo search` cannot reach the registry from here):
//! - `ros2-interfaces-jazzy` 0.0.4 (Dec 2024): pre-generated structs for all of ROS Index,
//!   implementing the `Message` trait of **ros2-client ^0.7.6** — a different major line from our
//!   0.12.1, so its impls do not satisfy our ros2-client; it cannot generate from our own `msg/`
//!   (which must stay the single source of truth) and carries no schema text or type hash.
//! - `roslibrust_codegen`: a real build-time generator (with RIHS01 hashes), but its output
//!   implements roslibrust's traits and types, not plain serde structs for ros2-client.
//! - `ros2msg`: a `.msg` parser only, no code generation.
//! - ros2-rust's `rosidl_generator_rs` and r2r's generator need a sourced ROS 2 installation.
//!
//! The subset needed here (primitives, fixed/bounded/unbounded arrays, strings, nested types,
//! constants, default values) is small, so this generator depends only on `sha2`.
//!
//! # What it emits
//!
//! `$OUT_DIR/ros_msgs.rs`, included by `src/msgs/mod.rs`: one module per package, one struct per
//! message, field order as in the `.msg` file (CDR is positional), `serde` derives, a `Default`
//! honouring `.msg` default values, associated constants, and an impl of `RosMessage` carrying
//! the ROS type name, the `ros2msg` schema text (the form rosbag2 and MCAP store) and the
//! REP-2011 `RIHS01_…` type hash. Also `MESSAGE_TYPES`, a table of all of them.
//!
//! The generator fails the build with a message naming file and line on anything it does not
//! understand (e.g. `wstring`, an unknown nested type), never silently.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

/// Primitive ROS types and their Rust spelling.
const PRIMITIVES: &[(&str, &str)] = &[
    ("bool", "bool"),
    ("byte", "u8"),
    ("char", "u8"),
    ("int8", "i8"),
    ("uint8", "u8"),
    ("int16", "i16"),
    ("uint16", "u16"),
    ("int32", "i32"),
    ("uint32", "u32"),
    ("int64", "i64"),
    ("uint64", "u64"),
    ("float32", "f32"),
    ("float64", "f64"),
    ("string", "String"),
];

/// Rust keywords that must be written as raw identifiers when used as field names.
const KEYWORDS: &[&str] = &[
    "as", "break", "const", "continue", "crate", "else", "enum", "extern", "false", "fn", "for",
    "if", "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub", "ref", "return",
    "self", "static", "struct", "super", "trait", "true", "type", "unsafe", "use", "where",
    "while", "async", "await", "dyn", "abstract", "become", "box", "do", "final", "macro",
    "override", "priv", "typeof", "unsized", "virtual", "yield", "try", "gen",
];

#[derive(Debug, Clone, PartialEq)]
enum Base {
    Primitive(String),
    /// Bounded string `string<=N`.
    BoundedString(u64),
    /// Nested message, fully qualified `pkg/Name`.
    Nested(String, String),
}

#[derive(Debug, Clone, PartialEq)]
enum Arity {
    Single,
    Fixed(u64),
    Bounded(u64),
    Unbounded,
}

#[derive(Debug, Clone)]
struct Field {
    base: Base,
    arity: Arity,
    name: String,
    default: Option<String>,
}

#[derive(Debug, Clone)]
struct Constant {
    ty: String,
    name: String,
    value: String,
}

#[derive(Debug, Clone)]
struct MsgDef {
    package: String,
    name: String,
    fields: Vec<Field>,
    constants: Vec<Constant>,
}

type Defs = BTreeMap<(String, String), MsgDef>;

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets this"));
    let msg_root = manifest.join("msg");
    println!("cargo:rerun-if-changed=msg");
    println!("cargo:rerun-if-changed=build.rs");
    let defs = match load_all(&msg_root) {
        Ok(defs) => defs,
        Err(e) => panic!("msg generator: {e}"),
    };
    if let Err(e) = check_references(&defs) {
        panic!("msg generator: {e}");
    }
    let code = generate(&defs);
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets this")).join("ros_msgs.rs");
    std::fs::write(&out, code).expect("write generated messages");
}

fn load_all(root: &Path) -> Result<Defs, String> {
    let mut defs = Defs::new();
    let mut packages: Vec<PathBuf> = std::fs::read_dir(root)
        .map_err(|e| format!("{}: {e}", root.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    packages.sort();
    for pkg_dir in packages {
        let package = pkg_dir
            .file_name()
            .and_then(|s| s.to_str())
            .ok_or_else(|| format!("bad package folder {}", pkg_dir.display()))?
            .to_string();
        let mut files: Vec<PathBuf> = std::fs::read_dir(&pkg_dir)
            .map_err(|e| format!("{}: {e}", pkg_dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "msg"))
            .collect();
        files.sort();
        for file in files {
            println!("cargo:rerun-if-changed={}", file.display());
            let name = file
                .file_stem()
                .and_then(|s| s.to_str())
                .ok_or_else(|| format!("bad file name {}", file.display()))?
                .to_string();
            let text =
                std::fs::read_to_string(&file).map_err(|e| format!("{}: {e}", file.display()))?;
            let def = parse_msg(&package, &name, &text)
                .map_err(|(line, e)| format!("{}:{line}: {e}", file.display()))?;
            defs.insert((package.clone(), name), def);
        }
    }
    if defs.is_empty() {
        return Err(format!("no .msg files under {}", root.display()));
    }
    Ok(defs)
}

/// Parses one `.msg` file. Errors carry the 1-based line number.
fn parse_msg(package: &str, name: &str, text: &str) -> Result<MsgDef, (usize, String)> {
    let mut fields = Vec::new();
    let mut constants = Vec::new();
    for (idx, raw) in text.lines().enumerate() {
        let lineno = idx + 1;
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let (ty, rest) = split_token(trimmed);
        let rest = rest.trim_start();
        if rest.is_empty() {
            return Err((lineno, format!("missing field name after type `{ty}`")));
        }
        // Constants: `TYPE NAME=VALUE` (spaces around `=` allowed).
        let name_end = rest
            .find(|c: char| c.is_whitespace() || c == '=')
            .unwrap_or(rest.len());
        let fname = &rest[..name_end];
        let after = rest[name_end..].trim_start();
        if let Some(value) = after.strip_prefix('=') {
            let value = if ty == "string" {
                value.trim().to_string()
            } else {
                strip_comment(value).trim().to_string()
            };
            if value.is_empty() {
                return Err((lineno, format!("constant `{fname}` has no value")));
            }
            if !PRIMITIVES.iter().any(|(p, _)| *p == ty) {
                return Err((
                    lineno,
                    format!("constant `{fname}` of non-primitive type `{ty}`"),
                ));
            }
            constants.push(Constant {
                ty: ty.to_string(),
                name: fname.to_string(),
                value,
            });
            continue;
        }
        let (base, arity) = parse_type(package, ty).map_err(|e| (lineno, e))?;
        if !fname
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
            || !fname.starts_with(|c: char| c.is_ascii_lowercase())
        {
            return Err((lineno, format!("invalid field name `{fname}`")));
        }
        let default = strip_comment(after).trim();
        let default = (!default.is_empty()).then(|| default.to_string());
        fields.push(Field {
            base,
            arity,
            name: fname.to_string(),
            default,
        });
    }
    Ok(MsgDef {
        package: package.to_string(),
        name: name.to_string(),
        fields,
        constants,
    })
}

fn split_token(s: &str) -> (&str, &str) {
    match s.find(char::is_whitespace) {
        Some(i) => (&s[..i], &s[i..]),
        None => (s, ""),
    }
}

/// Removes a trailing `# comment` outside of quotes.
fn strip_comment(s: &str) -> &str {
    let mut quote: Option<char> = None;
    for (i, c) in s.char_indices() {
        match (quote, c) {
            (None, '"' | '\'') => quote = Some(c),
            (Some(q), c) if c == q => quote = None,
            (None, '#') => return &s[..i],
            _ => {}
        }
    }
    s
}

fn parse_type(package: &str, ty: &str) -> Result<(Base, Arity), String> {
    let (base_str, arity) = match ty.find('[') {
        Some(open) => {
            let inner = ty[open + 1..]
                .strip_suffix(']')
                .ok_or_else(|| format!("bad array type `{ty}`"))?;
            let arity = if inner.is_empty() {
                Arity::Unbounded
            } else if let Some(n) = inner.strip_prefix("<=") {
                Arity::Bounded(
                    n.parse()
                        .map_err(|_| format!("bad array bound in `{ty}`"))?,
                )
            } else {
                Arity::Fixed(
                    inner
                        .parse()
                        .map_err(|_| format!("bad array size in `{ty}`"))?,
                )
            };
            (&ty[..open], arity)
        }
        None => (ty, Arity::Single),
    };
    let base = if let Some(n) = base_str.strip_prefix("string<=") {
        Base::BoundedString(
            n.parse()
                .map_err(|_| format!("bad string bound in `{ty}`"))?,
        )
    } else if base_str.starts_with("wstring") || base_str == "wchar" {
        return Err(format!("`{base_str}` is not supported by this generator"));
    } else if PRIMITIVES.iter().any(|(p, _)| *p == base_str) {
        Base::Primitive(base_str.to_string())
    } else if let Some((pkg, name)) = base_str.split_once('/') {
        let name = name.strip_prefix("msg/").unwrap_or(name);
        Base::Nested(pkg.to_string(), name.to_string())
    } else if base_str == "Header" {
        Base::Nested("std_msgs".into(), "Header".into())
    } else if base_str.starts_with(|c: char| c.is_ascii_uppercase()) {
        Base::Nested(package.to_string(), base_str.to_string())
    } else {
        return Err(format!("unknown type `{base_str}`"));
    };
    Ok((base, arity))
}

fn check_references(defs: &Defs) -> Result<(), String> {
    for def in defs.values() {
        for f in &def.fields {
            if let Base::Nested(p, n) = &f.base
                && !defs.contains_key(&(p.clone(), n.clone()))
            {
                return Err(format!(
                    "msg/{}/{}.msg: field `{}` uses `{p}/{n}`, which is not in msg/",
                    def.package, def.name, f.name
                ));
            }
        }
    }
    Ok(())
}

fn type_text(f: &Field) -> String {
    let mut s = match &f.base {
        Base::Primitive(p) => p.clone(),
        Base::BoundedString(n) => format!("string<={n}"),
        Base::Nested(p, n) => format!("{p}/{n}"),
    };
    match f.arity {
        Arity::Single => {}
        Arity::Fixed(n) => write!(s, "[{n}]").expect("string write"),
        Arity::Bounded(n) => write!(s, "[<={n}]").expect("string write"),
        Arity::Unbounded => s.push_str("[]"),
    }
    s
}

/// The normalised text of one definition: constants then fields, fully qualified nested types,
/// one line each, every line ending in `\n` (the layout rosbags and rosbag2 use).
fn def_text(def: &MsgDef) -> String {
    let mut s = String::new();
    for c in &def.constants {
        writeln!(s, "{} {}={}", c.ty, c.name, c.value).expect("string write");
    }
    for f in &def.fields {
        match &f.default {
            Some(d) => writeln!(s, "{} {} {d}", type_text(f), f.name),
            None => writeln!(s, "{} {}", type_text(f), f.name),
        }
        .expect("string write");
    }
    s
}

/// Dependencies in depth-first pre-order, each once.
fn deps(
    defs: &Defs,
    key: &(String, String),
    seen: &mut BTreeSet<(String, String)>,
    out: &mut Vec<(String, String)>,
) {
    for f in &defs[key].fields {
        if let Base::Nested(p, n) = &f.base {
            let k = (p.clone(), n.clone());
            if seen.insert(k.clone()) {
                out.push(k.clone());
                deps(defs, &k, seen, out);
            }
        }
    }
}

/// The `ros2msg` schema text: the definition, then per dependency a line of 80 `=`,
/// `MSG: pkg/Name` and its definition.
fn schema_text(defs: &Defs, key: &(String, String)) -> String {
    let mut s = def_text(&defs[key]);
    let mut seen = BTreeSet::new();
    seen.insert(key.clone());
    let mut list = Vec::new();
    deps(defs, key, &mut seen, &mut list);
    for k in list {
        write!(
            s,
            "{}\nMSG: {}/{}\n{}",
            "=".repeat(80),
            k.0,
            k.1,
            def_text(&defs[&k])
        )
        .expect("string write");
    }
    s
}

/// REP-2011 type id of a field (the `FIELD_TYPE_*` constants of type_description_interfaces).
fn type_id(f: &Field) -> u32 {
    let base = match &f.base {
        Base::Nested(..) => 1,
        Base::BoundedString(_) => 21,
        Base::Primitive(p) => match p.as_str() {
            "int8" => 2,
            "uint8" => 3,
            "int16" => 4,
            "uint16" => 5,
            "int32" => 6,
            "uint32" => 7,
            "int64" => 8,
            "uint64" => 9,
            "float32" => 10,
            "float64" => 11,
            "char" => 13,
            "bool" => 15,
            "byte" => 16,
            "string" => 17,
            other => unreachable!("primitive {other} has a type id"),
        },
    };
    base + match f.arity {
        Arity::Single => 0,
        Arity::Fixed(_) => 48,
        Arity::Bounded(_) => 96,
        Arity::Unbounded => 144,
    }
}

fn ros_type_name(p: &str, n: &str) -> String {
    format!("{p}/msg/{n}")
}

fn type_description_json(defs: &Defs, key: &(String, String)) -> String {
    let def = &defs[key];
    let mut s = format!(
        "{{\"type_name\": \"{}\", \"fields\": [",
        ros_type_name(&def.package, &def.name)
    );
    let placeholder = Field {
        base: Base::Primitive("uint8".into()),
        arity: Arity::Single,
        name: "structure_needs_at_least_one_member".into(),
        default: None,
    };
    let fields: Vec<&Field> = if def.fields.is_empty() {
        vec![&placeholder]
    } else {
        def.fields.iter().collect()
    };
    for (i, f) in fields.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        let capacity = match f.arity {
            Arity::Fixed(n) | Arity::Bounded(n) => n,
            _ => 0,
        };
        let string_capacity = match f.base {
            Base::BoundedString(n) => n,
            _ => 0,
        };
        let nested = match &f.base {
            Base::Nested(p, n) => ros_type_name(p, n),
            _ => String::new(),
        };
        write!(
            s,
            "{{\"name\": \"{}\", \"type\": {{\"type_id\": {}, \"capacity\": {capacity}, \"string_capacity\": {string_capacity}, \"nested_type_name\": \"{nested}\"}}}}",
            f.name,
            type_id(f)
        )
        .expect("string write");
    }
    s.push_str("]}");
    s
}

/// `RIHS01_<sha256>` of the type description, as rosidl (and rosbags) compute it.
fn rihs01(defs: &Defs, key: &(String, String)) -> String {
    let mut seen = BTreeSet::new();
    seen.insert(key.clone());
    let mut list = Vec::new();
    deps(defs, key, &mut seen, &mut list);
    // Referenced types sorted by full type name.
    let mut refs: Vec<(String, (String, String))> = list
        .into_iter()
        .map(|k| (ros_type_name(&k.0, &k.1), k))
        .collect();
    refs.sort();
    let referenced: Vec<String> = refs
        .iter()
        .map(|(_, k)| type_description_json(defs, k))
        .collect();
    let json = format!(
        "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
        type_description_json(defs, key),
        referenced.join(", ")
    );
    let digest = Sha256::digest(json.as_bytes());
    let mut hex = String::with_capacity(64);
    for b in digest {
        write!(hex, "{b:02x}").expect("string write");
    }
    format!("RIHS01_{hex}")
}

fn rust_primitive(p: &str) -> &'static str {
    PRIMITIVES
        .iter()
        .find(|(name, _)| *name == p)
        .map(|(_, r)| *r)
        .expect("checked primitive")
}

fn rust_base(b: &Base) -> String {
    match b {
        Base::Primitive(p) => rust_primitive(p).to_string(),
        Base::BoundedString(_) => "String".to_string(),
        Base::Nested(p, n) => format!("super::{p}::{n}"),
    }
}

fn is_byte(b: &Base) -> bool {
    matches!(b, Base::Primitive(p) if p == "uint8" || p == "byte" || p == "char")
}

fn rust_field_type(f: &Field) -> String {
    let b = rust_base(&f.base);
    match f.arity {
        Arity::Single => b,
        Arity::Fixed(n) => format!("[{b}; {n}]"),
        Arity::Bounded(_) | Arity::Unbounded => format!("Vec<{b}>"),
    }
}

fn field_ident(name: &str) -> String {
    if KEYWORDS.contains(&name) {
        format!("r#{name}")
    } else {
        name.to_string()
    }
}

/// A Rust literal for a primitive value written in a `.msg` file.
fn literal(ty: &str, value: &str) -> Result<String, String> {
    let v = value.trim();
    match ty {
        "bool" => match v.to_ascii_lowercase().as_str() {
            "true" | "1" => Ok("true".into()),
            "false" | "0" => Ok("false".into()),
            _ => Err(format!("bad bool `{v}`")),
        },
        "float32" | "float64" => v
            .parse::<f64>()
            .map(|x| format!("{x:?}"))
            .map_err(|_| format!("bad float `{v}`")),
        "string" => {
            let unquoted = if (v.starts_with('"') && v.ends_with('"') && v.len() >= 2)
                || (v.starts_with('\'') && v.ends_with('\'') && v.len() >= 2)
            {
                &v[1..v.len() - 1]
            } else {
                v
            };
            Ok(format!("{unquoted:?}"))
        }
        int => {
            let x: i128 = v.parse().map_err(|_| format!("bad integer `{v}`"))?;
            let (lo, hi): (i128, i128) = match int {
                "int8" => (i8::MIN.into(), i8::MAX.into()),
                "uint8" | "byte" | "char" => (0, u8::MAX.into()),
                "int16" => (i16::MIN.into(), i16::MAX.into()),
                "uint16" => (0, u16::MAX.into()),
                "int32" => (i32::MIN.into(), i32::MAX.into()),
                "uint32" => (0, u32::MAX.into()),
                "int64" => (i64::MIN.into(), i64::MAX.into()),
                "uint64" => (0, u64::MAX.into()),
                other => return Err(format!("no literal for type `{other}`")),
            };
            if x < lo || x > hi {
                return Err(format!("`{v}` out of range for {int}"));
            }
            Ok(x.to_string())
        }
    }
}

fn default_expr(def: &MsgDef, f: &Field) -> String {
    let fail = |e: String| -> ! {
        panic!(
            "msg generator: msg/{}/{}.msg field `{}` default: {e}",
            def.package, def.name, f.name
        )
    };
    let Some(d) = &f.default else {
        return match f.arity {
            Arity::Fixed(_) => {
                "::std::array::from_fn(|_| ::core::default::Default::default())".into()
            }
            _ => "::core::default::Default::default()".into(),
        };
    };
    let prim = match &f.base {
        Base::Primitive(p) => p.as_str(),
        Base::BoundedString(_) => "string",
        Base::Nested(..) => fail("nested types cannot have defaults".into()),
    };
    let conv = |lit: String| {
        if prim == "string" {
            format!("{lit}.to_string()")
        } else {
            lit
        }
    };
    match f.arity {
        Arity::Single => conv(literal(prim, d).unwrap_or_else(|e| fail(e))),
        _ => {
            let inner = d
                .trim()
                .strip_prefix('[')
                .and_then(|s| s.strip_suffix(']'))
                .unwrap_or_else(|| fail(format!("array default `{d}` is not `[...]`")));
            let items: Vec<String> = inner
                .split(',')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(|s| conv(literal(prim, s).unwrap_or_else(|e| fail(e))))
                .collect();
            match f.arity {
                Arity::Fixed(n) => {
                    if items.len() as u64 != n {
                        fail(format!("{} values for a [{n}] array", items.len()));
                    }
                    format!("[{}]", items.join(", "))
                }
                _ => format!("vec![{}]", items.join(", ")),
            }
        }
    }
}

fn generate(defs: &Defs) -> String {
    let mut s = String::new();
    s.push_str("// @generated by build.rs from msg/**/*.msg — do not edit.\n\n");
    let packages: BTreeSet<&String> = defs.keys().map(|(p, _)| p).collect();
    for pkg in &packages {
        writeln!(
            s,
            "/// Messages of the ROS 2 package `{pkg}` (generated from `msg/{pkg}/`)."
        )
        .expect("string write");
        writeln!(s, "pub mod {pkg} {{").expect("string write");
        for def in defs.values().filter(|d| &d.package == *pkg) {
            emit_struct(&mut s, defs, def);
        }
        s.push_str("}\n\n");
    }
    s.push_str("/// Every message type generated from `msg/`, sorted by type name.\n");
    s.push_str("pub const MESSAGE_TYPES: &[MessageType] = &[\n");
    let mut names: Vec<(String, &MsgDef)> = defs
        .values()
        .map(|d| (ros_type_name(&d.package, &d.name), d))
        .collect();
    names.sort_by(|a, b| a.0.cmp(&b.0));
    for (_, d) in &names {
        writeln!(s, "    <{}::{} as RosMessage>::TYPE,", d.package, d.name).expect("string write");
    }
    s.push_str("];\n\n");
    // Dispatch on a type name at run time: `dispatch_message_type!(name, |T| expr, default)`.
    s.push_str(
        "/// Runs `$body` with `$T` bound to the generated type named `$name`, else `$default`.\n",
    );
    s.push_str("macro_rules! dispatch_message_type {\n    ($name:expr, |$T:ident| $body:expr, $default:expr) => {\n        match $name {\n");
    for (n, d) in &names {
        writeln!(
            s,
            "            {n:?} => {{\n                type $T = $crate::msgs::{}::{};\n                $body\n            }}",
            d.package, d.name
        )
        .expect("string write");
    }
    s.push_str("            _ => $default,\n        }\n    };\n}\n");
    s
}

fn emit_struct(s: &mut String, defs: &Defs, def: &MsgDef) {
    let key = (def.package.clone(), def.name.clone());
    let ros_name = ros_type_name(&def.package, &def.name);
    let def_body = def_text(def);
    writeln!(
        s,
        "    /// ROS 2 message `{ros_name}`.\n    ///\n    /// ```text"
    )
    .expect("string write");
    for line in def_body.lines() {
        writeln!(s, "    /// {line}").expect("string write");
    }
    writeln!(s, "    /// ```").expect("string write");
    writeln!(
        s,
        "    #[derive(Debug, Clone, PartialEq, ::serde::Serialize, ::serde::Deserialize)]"
    )
    .expect("string write");
    writeln!(s, "    pub struct {} {{", def.name).expect("string write");
    if def.fields.is_empty() {
        s.push_str(
            "        /// Placeholder member every empty ROS 2 message carries on the wire.\n",
        );
        s.push_str("        pub structure_needs_at_least_one_member: u8,\n");
    }
    for f in &def.fields {
        writeln!(s, "        /// `{} {}`", type_text(f), f.name).expect("string write");
        match f.arity {
            Arity::Fixed(_) => {
                s.push_str("        #[serde(with = \"crate::msgs::fixed_array\")]\n");
            }
            Arity::Bounded(_) | Arity::Unbounded if is_byte(&f.base) => {
                s.push_str("        #[serde(with = \"::serde_bytes\")]\n");
            }
            _ => {}
        }
        writeln!(
            s,
            "        pub {}: {},",
            field_ident(&f.name),
            rust_field_type(f)
        )
        .expect("string write");
    }
    s.push_str("    }\n\n");
    // Default honouring .msg defaults.
    writeln!(s, "    impl ::core::default::Default for {} {{", def.name).expect("string write");
    s.push_str("        fn default() -> Self {\n            Self {\n");
    if def.fields.is_empty() {
        s.push_str("                structure_needs_at_least_one_member: 0,\n");
    }
    for f in &def.fields {
        writeln!(
            s,
            "                {}: {},",
            field_ident(&f.name),
            default_expr(def, f)
        )
        .expect("string write");
    }
    s.push_str("            }\n        }\n    }\n\n");
    if !def.constants.is_empty() {
        writeln!(s, "    impl {} {{", def.name).expect("string write");
        for c in &def.constants {
            let (ty, lit) = if c.ty == "string" {
                ("&'static str".to_string(), literal("string", &c.value))
            } else {
                (rust_primitive(&c.ty).to_string(), literal(&c.ty, &c.value))
            };
            let lit = lit.unwrap_or_else(|e| {
                panic!(
                    "msg generator: msg/{}/{}.msg constant {}: {e}",
                    def.package, def.name, c.name
                )
            });
            writeln!(s, "        /// Constant `{} {}={}`.", c.ty, c.name, c.value)
                .expect("string write");
            writeln!(s, "        pub const {}: {ty} = {lit};", c.name).expect("string write");
        }
        s.push_str("    }\n\n");
    }
    writeln!(s, "    impl crate::msgs::RosMessage for {} {{", def.name).expect("string write");
    writeln!(
        s,
        "        const TYPE: crate::msgs::MessageType = crate::msgs::MessageType {{\n            name: {:?},\n            definition: {:?},\n            type_hash: {:?},\n        }};",
        ros_name,
        schema_text(defs, &key),
        rihs01(defs, &key)
    )
    .expect("string write");
    s.push_str("    }\n\n");
    writeln!(s, "    impl ::ros2_client::Message for {} {{}}\n", def.name).expect("string write");
}
