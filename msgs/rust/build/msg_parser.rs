//! Parser for ROS 2 `.msg` files: the one source of truth for every message layout.
//!
//! Used by `build.rs` to generate the Rust types. It understands what ROS 2's rosidl accepts for
//! messages: primitive and nested fields, fixed arrays `T[N]`, sequences `T[]` and `T[<=N]`, bounded
//! strings `string<=N`, constants `TYPE NAME=VALUE` and field defaults `TYPE name VALUE`.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

#[derive(Debug, Clone, PartialEq)]
pub enum Primitive {
    Bool,
    Byte,
    Char,
    Int8,
    UInt8,
    Int16,
    UInt16,
    Int32,
    UInt32,
    Int64,
    UInt64,
    Float32,
    Float64,
    String,
}

impl Primitive {
    fn parse(name: &str) -> Option<Primitive> {
        Some(match name {
            "bool" => Primitive::Bool,
            "byte" => Primitive::Byte,
            "char" => Primitive::Char,
            "int8" => Primitive::Int8,
            "uint8" => Primitive::UInt8,
            "int16" => Primitive::Int16,
            "uint16" => Primitive::UInt16,
            "int32" => Primitive::Int32,
            "uint32" => Primitive::UInt32,
            "int64" => Primitive::Int64,
            "uint64" => Primitive::UInt64,
            "float32" => Primitive::Float32,
            "float64" => Primitive::Float64,
            "string" => Primitive::String,
            _ => return None,
        })
    }

    pub fn rust_type(&self) -> &'static str {
        match self {
            Primitive::Bool => "bool",
            Primitive::Byte | Primitive::Char | Primitive::UInt8 => "u8",
            Primitive::Int8 => "i8",
            Primitive::Int16 => "i16",
            Primitive::UInt16 => "u16",
            Primitive::Int32 => "i32",
            Primitive::UInt32 => "u32",
            Primitive::Int64 => "i64",
            Primitive::UInt64 => "u64",
            Primitive::Float32 => "f32",
            Primitive::Float64 => "f64",
            Primitive::String => "::std::string::String",
        }
    }

    pub fn is_float(&self) -> bool {
        matches!(self, Primitive::Float32 | Primitive::Float64)
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum BaseType {
    Primitive(Primitive),
    /// A nested message, fully qualified.
    Message {
        package: String,
        name: String,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    Single,
    Fixed(usize),
    /// A sequence, with its upper bound when it has one.
    Sequence(Option<usize>),
}

#[derive(Debug, Clone)]
pub struct Field {
    pub name: String,
    pub base: BaseType,
    pub shape: Shape,
    /// Upper bound of a `string<=N`.
    pub string_bound: Option<usize>,
    /// Default value literal, as written.
    pub default: Option<String>,
}

#[derive(Debug, Clone)]
pub struct Constant {
    pub name: String,
    pub primitive: Primitive,
    pub value: String,
}

#[derive(Debug, Clone)]
pub struct MessageDef {
    pub package: String,
    pub name: String,
    /// The file's text exactly as written (used for the ros2msg schema in MCAP).
    pub text: String,
    pub fields: Vec<Field>,
    pub constants: Vec<Constant>,
}

#[derive(Debug)]
pub struct ParseError {
    pub file: String,
    pub line: usize,
    pub message: String,
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}: {}", self.file, self.line, self.message)
    }
}

pub fn parse_message(package: &str, name: &str, text: &str, file: &str) -> Result<MessageDef, ParseError> {
    let mut fields = Vec::new();
    let mut constants = Vec::new();
    for (index, raw) in text.lines().enumerate() {
        let err = |message: String| ParseError { file: file.to_string(), line: index + 1, message };
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let (type_token, rest) = split_token(trimmed);
        let (base_name, shape) = parse_shape(type_token).map_err(&err)?;
        let (base_name, string_bound) = match base_name.split_once("<=") {
            Some((b, bound)) => {
                (b, Some(bound.parse::<usize>().map_err(|_| err(format!("bad string bound in `{type_token}`")))?))
            }
            None => (base_name, None),
        };
        let base = match Primitive::parse(base_name) {
            Some(p) => BaseType::Primitive(p),
            None => {
                let (pkg, msg) = match base_name.split_once('/') {
                    Some((p, m)) => (p.to_string(), m.to_string()),
                    None => (package.to_string(), base_name.to_string()),
                };
                if !is_identifier(&pkg) || !is_identifier(&msg) {
                    return Err(err(format!("bad type name `{base_name}`")));
                }
                BaseType::Message { package: pkg, name: msg }
            }
        };
        // A constant is `TYPE NAME=VALUE`; string constants keep '#' characters in their value.
        let is_constant = match (rest.find('='), rest.find('#')) {
            (Some(eq), Some(hash)) => eq < hash,
            (Some(_), None) => true,
            _ => false,
        };
        if let (true, Some((const_name, value))) = (is_constant, rest.split_once('=')) {
            let const_name = const_name.trim();
            if const_name.contains(char::is_whitespace) {
                return Err(err(format!("`=` after a default value in `{trimmed}`")));
            }
            let BaseType::Primitive(primitive) = base else {
                return Err(err(format!("constant `{const_name}` must have a primitive type")));
            };
            if shape != Shape::Single {
                return Err(err(format!("constant `{const_name}` cannot be an array")));
            }
            let value = if primitive == Primitive::String {
                value.trim().to_string()
            } else {
                strip_comment(value).trim().to_string()
            };
            constants.push(Constant { name: const_name.to_string(), primitive, value });
            continue;
        }
        let rest = strip_comment(rest).trim();
        let (field_name, default) = split_token(rest);
        if !is_identifier(field_name) {
            return Err(err(format!("bad field name `{field_name}`")));
        }
        let default = default.trim();
        fields.push(Field {
            name: field_name.to_string(),
            base,
            shape,
            string_bound,
            default: (!default.is_empty()).then(|| default.to_string()),
        });
    }
    Ok(MessageDef { package: package.to_string(), name: name.to_string(), text: text.to_string(), fields, constants })
}

/// Reads every `<root>/**/<package>/msg/<Name>.msg` below the given roots.
pub fn load_tree(roots: &[&Path]) -> Result<BTreeMap<(String, String), MessageDef>, String> {
    let mut out = BTreeMap::new();
    for root in roots {
        let mut files = Vec::new();
        collect_msg_files(root, &mut files).map_err(|e| format!("{}: {e}", root.display()))?;
        for file in files {
            let name = file.file_stem().and_then(|s| s.to_str()).ok_or("bad file name")?.to_string();
            let package = file
                .parent()
                .and_then(|msg_dir| msg_dir.parent())
                .and_then(|pkg_dir| pkg_dir.file_name())
                .and_then(|s| s.to_str())
                .ok_or_else(|| format!("{}: not inside <package>/msg/", file.display()))?
                .to_string();
            let text = std::fs::read_to_string(&file).map_err(|e| format!("{}: {e}", file.display()))?;
            let def = parse_message(&package, &name, &text, &file.display().to_string()).map_err(|e| e.to_string())?;
            if out.insert((package.clone(), name.clone()), def).is_some() {
                return Err(format!("{package}/{name} is defined twice"));
            }
        }
    }
    // Every nested type must exist.
    for def in out.values() {
        for field in &def.fields {
            if let BaseType::Message { package, name } = &field.base {
                if !out.contains_key(&(package.clone(), name.clone())) {
                    return Err(format!(
                        "{}/{}: field `{}` uses unknown type {package}/{name}",
                        def.package, def.name, field.name
                    ));
                }
            }
        }
    }
    Ok(out)
}

fn collect_msg_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) -> std::io::Result<()> {
    let mut entries: Vec<_> = std::fs::read_dir(dir)?.collect::<Result<_, _>>()?;
    entries.sort_by_key(|e| e.path());
    for entry in entries {
        let path = entry.path();
        if path.is_dir() {
            collect_msg_files(&path, out)?;
        } else if path.extension().is_some_and(|e| e == "msg")
            && path.parent().and_then(|p| p.file_name()).is_some_and(|n| n == "msg")
        {
            out.push(path);
        }
    }
    Ok(())
}

fn split_token(s: &str) -> (&str, &str) {
    let s = s.trim_start();
    match s.find(char::is_whitespace) {
        Some(i) => (&s[..i], &s[i..]),
        None => (s, ""),
    }
}

fn strip_comment(s: &str) -> &str {
    match s.find('#') {
        Some(i) => &s[..i],
        None => s,
    }
}

fn parse_shape(token: &str) -> Result<(&str, Shape), String> {
    let Some(open) = token.find('[') else {
        return Ok((token, Shape::Single));
    };
    let inner = token[open + 1..].strip_suffix(']').ok_or_else(|| format!("unclosed `[` in `{token}`"))?;
    let shape = if inner.is_empty() {
        Shape::Sequence(None)
    } else if let Some(bound) = inner.strip_prefix("<=") {
        Shape::Sequence(Some(bound.parse().map_err(|_| format!("bad sequence bound in `{token}`"))?))
    } else {
        Shape::Fixed(inner.parse().map_err(|_| format!("bad array size in `{token}`"))?)
    };
    Ok((&token[..open], shape))
}

fn is_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    chars.next().is_some_and(|c| c.is_ascii_alphabetic()) && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}
