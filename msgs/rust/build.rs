//! Generates the Rust message types from the `.msg` files in `msgs/` (the one source of truth).

#[path = "build/msg_parser.rs"]
mod msg_parser;

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;
use std::path::{Path, PathBuf};

use msg_parser::{BaseType, Field, MessageDef, Primitive, Shape};

type Defs = BTreeMap<(String, String), MessageDef>;

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let msgs_root = manifest.parent().unwrap().to_path_buf();
    let roots = [msgs_root.join("abot_msgs"), msgs_root.join("std")];
    for root in &roots {
        println!("cargo:rerun-if-changed={}", root.display());
    }
    println!("cargo:rerun-if-changed=build/msg_parser.rs");
    let root_refs: Vec<&Path> = roots.iter().map(|p| p.as_path()).collect();
    let defs = match msg_parser::load_tree(&root_refs) {
        Ok(defs) => defs,
        Err(e) => panic!("message definitions are invalid: {e}"),
    };
    for def in defs.values() {
        let rel = if def.package == "abot_msgs" {
            format!("abot_msgs/msg/{}.msg", def.name)
        } else {
            format!("std/{}/msg/{}.msg", def.package, def.name)
        };
        println!("cargo:rerun-if-changed={}", msgs_root.join(rel).display());
    }
    let code = generate(&defs);
    let out_dir = PathBuf::from(std::env::var("OUT_DIR").unwrap());
    std::fs::write(out_dir.join("generated.rs"), code).unwrap();
    let topics_file = msgs_root.join("topics.yaml");
    println!("cargo:rerun-if-changed={}", topics_file.display());
    match generate_topics(&topics_file, &defs) {
        Ok(code) => std::fs::write(out_dir.join("topics.rs"), code).unwrap(),
        Err(e) => panic!("{}: {e}", topics_file.display()),
    }
    let shm_file = msgs_root.join("shm.yaml");
    println!("cargo:rerun-if-changed={}", shm_file.display());
    match generate_shm(&shm_file) {
        Ok(code) => std::fs::write(out_dir.join("shm.rs"), code).unwrap(),
        Err(e) => panic!("{}: {e}", shm_file.display()),
    }
}

/// One entry of `msgs/shm.yaml`.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ShmEntry {
    key: String,
    name: String,
    element: String,
    header: String,
    rate_hz: Option<f64>,
}

/// `abot_msgs::shm`: one constant per shared-memory channel (unique keys and names).
fn generate_shm(path: &Path) -> Result<String, String> {
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    let entries: Vec<ShmEntry> = serde_yaml::from_str(&text).map_err(|e| e.to_string())?;
    let mut out =
        String::from("/// The graph's shared-memory channels, declared once in `msgs/shm.yaml`.\npub mod shm {\n");
    out.push_str("    pub use crate::ShmChannel;\n");
    let (mut keys, mut names) = (BTreeSet::new(), BTreeSet::new());
    for c in &entries {
        if !keys.insert(c.key.clone()) || !names.insert(c.name.clone()) || c.name.starts_with('/') {
            return Err(format!("{}: keys and names are unique, and a name is relative", c.key));
        }
        if c.rate_hz.is_some_and(|r| !(r.is_finite() && r > 0.0)) {
            return Err(format!("{}: rate_hz must be > 0 or null", c.key));
        }
        writeln!(
            out,
            "    pub const {}: ShmChannel = ShmChannel {{ name: {:?}, element: {:?}, header: {:?}, rate_hz: {:?} }};",
            c.key.to_uppercase(),
            c.name,
            c.element,
            c.header,
            c.rate_hz
        )
        .unwrap();
    }
    out.push_str("}\n");
    Ok(out)
}

/// One entry of `msgs/topics.yaml`.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct TopicEntry {
    key: String,
    name: String,
    #[serde(rename = "type")]
    type_name: String,
    qos: String,
    foreign: bool,
    rate_hz: Option<f64>,
}

/// `abot_msgs::topics`: one typed constant per declared topic, and `ALL`. Every entry is checked
/// here (unique key and name, a known type and QoS preset), so a bad declaration fails the build.
fn generate_topics(path: &Path, defs: &Defs) -> Result<String, String> {
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    let entries: Vec<TopicEntry> = serde_yaml::from_str(&text).map_err(|e| e.to_string())?;
    let mut out = String::from("/// The graph's topics, declared once in `msgs/topics.yaml`.\npub mod topics {\n");
    let (mut keys, mut names) = (BTreeSet::new(), BTreeSet::new());
    for t in &entries {
        let (package, name) =
            t.type_name.split_once('/').ok_or_else(|| format!("{}: type `{}` is not pkg/Name", t.key, t.type_name))?;
        if !defs.contains_key(&(package.to_string(), name.to_string())) {
            return Err(format!("{}: unknown message type `{}`", t.key, t.type_name));
        }
        let qos = match t.qos.as_str() {
            "default" => "Default",
            "sensor" => "Sensor",
            "command" => "Command",
            "latched" => "Latched",
            other => return Err(format!("{}: unknown qos `{other}` (default, sensor, command, latched)", t.key)),
        };
        if !t.name.starts_with('/') || !keys.insert(t.key.clone()) || !names.insert(t.name.clone()) {
            return Err(format!("{}: a topic name starts with `/`, and keys and names are unique", t.key));
        }
        if t.rate_hz.is_some_and(|r| !(r.is_finite() && r > 0.0)) {
            return Err(format!("{}: rate_hz must be > 0 or null", t.key));
        }
        let rate = t.rate_hz.map_or("None".to_string(), |r| format!("Some({r:?})"));
        writeln!(out, "    /// `{}` ({}).", t.name, t.type_name).unwrap();
        writeln!(
            out,
            "    pub const {}: crate::topic::Topic<crate::{package}::msg::{name}> = crate::topic::Topic::new(crate::topic::TopicDecl {{ key: {:?}, name: {:?}, ros_type: \"{package}/msg/{name}\", qos: crate::topic::QosPreset::{qos}, foreign: {}, rate_hz: {rate} }});",
            t.key.to_uppercase(),
            t.key,
            t.name,
            t.foreign,
        )
        .unwrap();
    }
    writeln!(out, "    /// Every declared topic, in the file's order.").unwrap();
    writeln!(out, "    pub const ALL: &[crate::topic::TopicDecl] = &[").unwrap();
    for t in &entries {
        writeln!(out, "        {}.decl,", t.key.to_uppercase()).unwrap();
    }
    writeln!(out, "    ];\n}}").unwrap();
    Ok(out)
}

fn generate(defs: &Defs) -> String {
    let mut out = String::new();
    let packages: BTreeSet<&str> = defs.keys().map(|(p, _)| p.as_str()).collect();
    for package in &packages {
        writeln!(out, "/// Messages of the ROS 2 package `{package}`.").unwrap();
        writeln!(out, "pub mod {package} {{\n/// `{package}/msg/*`\npub mod msg {{").unwrap();
        for def in defs.values().filter(|d| d.package == *package) {
            generate_struct(&mut out, def, defs);
        }
        writeln!(out, "}}\n}}").unwrap();
    }
    writeln!(out, "/// Every message type this crate knows, with its codec entry points.").unwrap();
    writeln!(out, "pub static ALL_TYPES: &[crate::TypeInfo] = &[").unwrap();
    for def in defs.values() {
        let path = format!("crate::{}::msg::{}", def.package, def.name);
        writeln!(out, "    crate::TypeInfo::of::<{path}>(),").unwrap();
    }
    writeln!(out, "];").unwrap();
    writeln!(out, "/// Calls `visitor` with the static type named `ros_type_name` (`pkg/msg/Name`).").unwrap();
    writeln!(
        out,
        "pub fn visit_type<V: crate::TypeVisitor>(ros_type_name: &str, visitor: V) -> Option<V::Output> {{\n    match ros_type_name {{"
    )
    .unwrap();
    for def in defs.values() {
        writeln!(
            out,
            "        \"{pkg}/msg/{name}\" => Some(visitor.visit::<crate::{pkg}::msg::{name}>()),",
            pkg = def.package,
            name = def.name
        )
        .unwrap();
    }
    writeln!(out, "        _ => None,\n    }}\n}}").unwrap();
    out
}

fn rust_ident(name: &str) -> String {
    const KEYWORDS: &[&str] = &[
        "as", "break", "const", "continue", "crate", "else", "enum", "extern", "false", "fn", "for", "if", "impl",
        "in", "let", "loop", "match", "mod", "move", "mut", "pub", "ref", "return", "self", "static", "struct",
        "super", "trait", "true", "type", "unsafe", "use", "where", "while", "async", "await", "dyn", "abstract",
        "become", "box", "do", "final", "macro", "override", "priv", "typeof", "unsized", "virtual", "yield", "try",
        "gen",
    ];
    if KEYWORDS.contains(&name) {
        format!("r#{name}")
    } else {
        name.to_string()
    }
}

fn element_type(field: &Field) -> String {
    match &field.base {
        BaseType::Primitive(p) => p.rust_type().to_string(),
        BaseType::Message { package, name } => format!("crate::{package}::msg::{name}"),
    }
}

fn field_type(field: &Field) -> String {
    let elem = element_type(field);
    match field.shape {
        Shape::Single => elem,
        Shape::Fixed(n) => format!("[{elem}; {n}]"),
        Shape::Sequence(_) => format!("::std::vec::Vec<{elem}>"),
    }
}

fn literal(primitive: &Primitive, value: &str, context: &str) -> String {
    match primitive {
        Primitive::String => {
            let unquoted = value
                .strip_prefix('"')
                .and_then(|v| v.strip_suffix('"'))
                .or_else(|| value.strip_prefix('\'').and_then(|v| v.strip_suffix('\'')))
                .unwrap_or(value);
            format!("{unquoted:?}")
        }
        Primitive::Bool => match value {
            "true" | "True" | "1" => "true".into(),
            "false" | "False" | "0" => "false".into(),
            _ => panic!("{context}: bad bool literal `{value}`"),
        },
        p if p.is_float() => {
            let v: f64 = value.parse().unwrap_or_else(|_| panic!("{context}: bad float literal `{value}`"));
            format!("{v:?}_{}", p.rust_type())
        }
        p => {
            let v: i128 = value.parse().unwrap_or_else(|_| panic!("{context}: bad integer literal `{value}`"));
            format!("{v}_{}", p.rust_type())
        }
    }
}

fn default_expr(field: &Field, context: &str) -> String {
    let single = match (&field.default, &field.base) {
        (Some(value), BaseType::Primitive(p)) if field.shape == Shape::Single => {
            let lit = literal(p, value, context);
            return if *p == Primitive::String { format!("{lit}.to_string()") } else { lit };
        }
        (Some(_), _) => panic!("{context}: defaults are supported on single primitive fields only"),
        (None, _) => "::std::default::Default::default()",
    };
    match field.shape {
        Shape::Fixed(_) => format!("::std::array::from_fn(|_| {single})"),
        _ => single.to_string(),
    }
}

/// A deterministic, non-default value for a field, different per seed and per field index.
fn sample_expr(field: &Field, index: usize) -> String {
    let elem = |seed: &str| match &field.base {
        BaseType::Primitive(Primitive::Bool) => format!("({seed}).wrapping_add({index}).is_multiple_of(2)"),
        BaseType::Primitive(Primitive::String) => format!("format!(\"s{{}}_{index}\", {seed})"),
        BaseType::Primitive(Primitive::Float64) => format!("crate::sample::float({seed}, {index})"),
        BaseType::Primitive(p) if p.is_float() => {
            format!("crate::sample::float({seed}, {index}) as {}", p.rust_type())
        }
        BaseType::Primitive(Primitive::UInt64) => format!("crate::sample::int({seed}, {index})"),
        BaseType::Primitive(p) => format!("crate::sample::int({seed}, {index}) as {}", p.rust_type()),
        BaseType::Message { package, name } => format!(
            "<crate::{package}::msg::{name} as crate::Sample>::sample(({seed}).wrapping_mul(3).wrapping_add({index}))"
        ),
    };
    match field.shape {
        Shape::Single => elem("seed"),
        Shape::Fixed(_) => format!("::std::array::from_fn(|k| {})", elem("seed.wrapping_add(k as u64)")),
        Shape::Sequence(bound) => {
            let max = bound.unwrap_or(3).clamp(1, 3);
            format!("(0..(seed.wrapping_add({index}) % {max} + 1)).map(|k| {}).collect()", elem("seed.wrapping_add(k)"))
        }
    }
}

fn generate_struct(out: &mut String, def: &MessageDef, defs: &Defs) {
    let name = &def.name;
    let context = format!("{}/{}", def.package, name);
    let doc: Vec<&str> = def
        .text
        .lines()
        .take_while(|l| l.trim_start().starts_with('#'))
        .map(|l| l.trim_start().trim_start_matches('#').trim())
        .collect();
    writeln!(out, "/// `{}/msg/{}`{}", def.package, name, if doc.is_empty() { "" } else { ":" }).unwrap();
    for line in doc {
        writeln!(out, "/// {line}").unwrap();
    }
    writeln!(out, "#[derive(Debug, Clone, PartialEq, ::serde::Serialize, ::serde::Deserialize)]").unwrap();
    writeln!(out, "pub struct {name} {{").unwrap();
    for field in &def.fields {
        match (&field.shape, field.string_bound) {
            (Shape::Sequence(Some(n)), _) => writeln!(out, "    /// At most {n} elements.").unwrap(),
            (_, Some(n)) => writeln!(out, "    /// Strings of at most {n} characters.").unwrap(),
            _ => {}
        }
        if matches!(field.shape, Shape::Fixed(_)) {
            writeln!(out, "    #[serde(with = \"crate::fixed_array\")]").unwrap();
        }
        writeln!(out, "    pub {}: {},", rust_ident(&field.name), field_type(field)).unwrap();
    }
    writeln!(out, "}}").unwrap();

    // Written out rather than derived: fixed arrays longer than 32 and .msg defaults need it.
    writeln!(out, "#[allow(clippy::derivable_impls)]\nimpl ::std::default::Default for {name} {{\n    fn default() -> Self {{\n        Self {{").unwrap();
    for field in &def.fields {
        writeln!(out, "            {}: {},", rust_ident(&field.name), default_expr(field, &context)).unwrap();
    }
    writeln!(out, "        }}\n    }}\n}}").unwrap();

    if !def.constants.is_empty() {
        writeln!(out, "impl {name} {{").unwrap();
        for c in &def.constants {
            let ty =
                if c.primitive == Primitive::String { "&str".to_string() } else { c.primitive.rust_type().to_string() };
            writeln!(out, "    pub const {}: {ty} = {};", c.name, literal(&c.primitive, &c.value, &context)).unwrap();
        }
        writeln!(out, "}}").unwrap();
    }

    writeln!(out, "impl crate::Sample for {name} {{").unwrap();
    writeln!(out, "    #[allow(unused_variables)]\n    fn sample(seed: u64) -> Self {{\n        Self {{").unwrap();
    for (index, field) in def.fields.iter().enumerate() {
        writeln!(out, "            {}: {},", rust_ident(&field.name), sample_expr(field, index)).unwrap();
    }
    writeln!(out, "        }}\n    }}\n}}").unwrap();

    writeln!(out, "#[cfg(feature = \"dds\")]\nimpl ::ros2_client::Message for {name} {{}}").unwrap();
    writeln!(out, "impl crate::RosMessage for {name} {{").unwrap();
    writeln!(out, "    const PACKAGE: &'static str = {:?};", def.package).unwrap();
    writeln!(out, "    const NAME: &'static str = {name:?};").unwrap();
    writeln!(out, "    const DEFINITION: &'static str = {:?};", def.text).unwrap();
    writeln!(out, "    const SCHEMA: &'static str = {:?};", schema_text(def, defs)).unwrap();
    writeln!(out, "}}").unwrap();
}

/// The `ros2msg` schema as rosbag2 writes it into MCAP: the type's own text, then the text of every
/// type it depends on (transitively, each once), each after a line of 80 `=` and `MSG: pkg/Name`.
fn schema_text(def: &MessageDef, defs: &Defs) -> String {
    let mut order = Vec::new();
    let mut seen = BTreeSet::new();
    collect_dependencies(def, defs, &mut seen, &mut order);
    let mut text = def.text.trim_end().to_string();
    text.push('\n');
    for (package, name) in order {
        let dep = &defs[&(package.clone(), name.clone())];
        text.push_str(&"=".repeat(80));
        text.push_str(&format!("\nMSG: {package}/{name}\n"));
        text.push_str(dep.text.trim_end());
        text.push('\n');
    }
    text
}

fn collect_dependencies(
    def: &MessageDef,
    defs: &Defs,
    seen: &mut BTreeSet<(String, String)>,
    order: &mut Vec<(String, String)>,
) {
    for field in &def.fields {
        if let BaseType::Message { package, name } = &field.base {
            let key = (package.clone(), name.clone());
            if seen.insert(key.clone()) {
                order.push(key.clone());
                collect_dependencies(&defs[&key], defs, seen, order);
            }
        }
    }
}
