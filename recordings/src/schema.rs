//! ROS 2 `.msg` definitions embedded from `recordings/msg/` and the `ros2msg` schema text
//! built from them.
//!
//! The `.msg` files under `recordings/msg/` are the single source of truth: they are what ROS 2
//! users build with colcon, and [`definition`] returns their text verbatim (`include_str!`).
//! [`full_text`] appends every dependency, recursively and each once, after a line of 80 `=` and
//! a line `MSG: pkg/msg/Type` (the `ros2msg` convention of the MCAP registry, which `ros2 bag`,
//! Foxglove, `mcap_ros2` and `rosbags` all read).

/// The separator line between concatenated definitions (80 `=`).
pub const SEPARATOR: &str =
    "================================================================================";

/// Every definition this crate embeds: `(type name, .msg text)`.
const DEFINITIONS: &[(&str, &str)] = &[
    (
        "evdp_msgs/msg/RigSample",
        include_str!("../msg/evdp_msgs/msg/RigSample.msg"),
    ),
    (
        "evdp_msgs/msg/TwinPrediction",
        include_str!("../msg/evdp_msgs/msg/TwinPrediction.msg"),
    ),
    (
        "evdp_msgs/msg/Residual",
        include_str!("../msg/evdp_msgs/msg/Residual.msg"),
    ),
    (
        "evdp_msgs/msg/Diagnostics",
        include_str!("../msg/evdp_msgs/msg/Diagnostics.msg"),
    ),
    (
        "evdp_msgs/msg/FaultEvent",
        include_str!("../msg/evdp_msgs/msg/FaultEvent.msg"),
    ),
    (
        "can_msgs/msg/Frame",
        include_str!("../msg/can_msgs/msg/Frame.msg"),
    ),
    (
        "std_msgs/msg/Header",
        include_str!("../msg/std_msgs/msg/Header.msg"),
    ),
    (
        "builtin_interfaces/msg/Time",
        include_str!("../msg/builtin_interfaces/msg/Time.msg"),
    ),
];

/// The ROS 2 primitive field types (`.msg` spelling).
pub const PRIMITIVE_TYPES: &[&str] = &[
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
];

/// Names of every embedded definition, in a fixed order.
pub fn type_names() -> impl Iterator<Item = &'static str> {
    DEFINITIONS.iter().map(|(name, _)| *name)
}

/// The `.msg` text of an embedded type, exactly as in its file.
pub fn definition(type_name: &str) -> Option<&'static str> {
    let wanted = normalize_type_name(type_name, "")?;
    DEFINITIONS
        .iter()
        .find(|(name, _)| *name == wanted)
        .map(|(_, text)| *text)
}

/// One field line of a `.msg` file, comments stripped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MsgField {
    /// The type as written, including any array suffix (`uint8[8]`, `std_msgs/Header`).
    pub ty: String,
    /// The field name.
    pub name: String,
}

impl MsgField {
    /// The type without its array suffix (`uint8` for `uint8[8]`).
    pub fn base_type(&self) -> &str {
        self.ty.split('[').next().unwrap_or(&self.ty)
    }

    /// `Some(n)` for a fixed-size array `T[n]`, `None` otherwise.
    pub fn fixed_array_len(&self) -> Option<usize> {
        let open = self.ty.find('[')?;
        let inner = self.ty.get(open + 1..self.ty.len().checked_sub(1)?)?;
        inner.parse().ok()
    }
}

/// Parses the field lines of a `.msg` text: type and name per line, comments, blank lines and
/// constants (`TYPE NAME=VALUE`) left out. A default value after the name is ignored.
pub fn parse_fields(text: &str) -> Vec<MsgField> {
    let mut fields = Vec::new();
    for line in text.lines() {
        let line = match line.find('#') {
            Some(at) => &line[..at],
            None => line,
        };
        let line = line.trim();
        let Some((ty, rest)) = line.split_once(char::is_whitespace) else {
            continue;
        };
        if rest.contains('=') {
            continue; // a constant (`int32 X=1`), not a field
        }
        let Some(name) = rest.split_whitespace().next() else {
            continue;
        };
        fields.push(MsgField {
            ty: ty.to_string(),
            name: name.to_string(),
        });
    }
    fields
}

/// Whether a base type (no array suffix) is a ROS 2 primitive.
pub fn is_primitive(base_type: &str) -> bool {
    PRIMITIVE_TYPES.contains(&base_type)
        || base_type.starts_with("string<=")
        || base_type.starts_with("wstring<=")
}

/// Normalises a type reference to `pkg/msg/Type`: `std_msgs/Header` becomes
/// `std_msgs/msg/Header`, a bare `Type` is taken from `package`. `None` for a name that is not
/// of these forms.
pub fn normalize_type_name(name: &str, package: &str) -> Option<String> {
    let parts: Vec<&str> = name.split('/').collect();
    let valid = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    match parts.as_slice() {
        [pkg, ty] if valid(pkg) && valid(ty) => Some(format!("{pkg}/msg/{ty}")),
        [pkg, ns, ty] if valid(pkg) && valid(ns) && valid(ty) => Some(format!("{pkg}/{ns}/{ty}")),
        [ty] if valid(ty) && valid(package) => Some(format!("{package}/msg/{ty}")),
        _ => None,
    }
}

/// The direct dependencies of a `.msg` text, normalised, in order of first appearance.
pub fn dependencies(text: &str, package: &str) -> Vec<String> {
    let mut deps: Vec<String> = Vec::new();
    for field in parse_fields(text) {
        let base = field.base_type();
        if is_primitive(base) {
            continue;
        }
        if let Some(dep) = normalize_type_name(base, package) {
            if !deps.contains(&dep) {
                deps.push(dep);
            }
        }
    }
    deps
}

/// The complete `ros2msg` schema text of an embedded type: its `.msg` text, then each
/// dependency (depth first, in order of first appearance, each once) after a separator line and
/// `MSG: pkg/msg/Type`. `None` if the type or one of its dependencies is not embedded.
pub fn full_text(type_name: &str) -> Option<String> {
    let root = normalize_type_name(type_name, "")?;
    let mut out = String::new();
    out.push_str(definition(&root)?.trim_end_matches('\n'));
    let mut seen = vec![root.clone()];
    append_dependencies(&root, &mut seen, &mut out, 0)?;
    out.push('\n');
    Some(out)
}

fn append_dependencies(
    type_name: &str,
    seen: &mut Vec<String>,
    out: &mut String,
    depth: usize,
) -> Option<()> {
    if depth > 32 {
        return None; // a cycle; cannot happen with the embedded set, but never recurse forever
    }
    let text = definition(type_name)?;
    let package = type_name.split('/').next().unwrap_or("");
    for dep in dependencies(text, package) {
        if seen.contains(&dep) {
            continue;
        }
        seen.push(dep.clone());
        out.push('\n');
        out.push_str(SEPARATOR);
        out.push_str("\nMSG: ");
        out.push_str(&dep);
        out.push('\n');
        out.push_str(definition(&dep)?.trim_end_matches('\n'));
        append_dependencies(&dep, seen, out, depth + 1)?;
    }
    Some(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_embedded_type_has_a_complete_schema() {
        for name in type_names() {
            let text = full_text(name).unwrap_or_else(|| panic!("no full text for {name}"));
            assert!(
                text.starts_with(definition(name).unwrap().trim_end()),
                "{name}"
            );
        }
    }

    #[test]
    fn rig_sample_schema_lists_each_dependency_once_in_order() {
        let text = full_text("evdp_msgs/msg/RigSample").unwrap();
        let msg_lines: Vec<&str> = text.lines().filter(|l| l.starts_with("MSG: ")).collect();
        assert_eq!(
            msg_lines,
            [
                "MSG: std_msgs/msg/Header",
                "MSG: builtin_interfaces/msg/Time"
            ]
        );
        assert_eq!(text.lines().filter(|l| *l == SEPARATOR).count(), 2);
        // Each separator is its own line, directly followed by the MSG line.
        let lines: Vec<&str> = text.lines().collect();
        for (i, line) in lines.iter().enumerate() {
            if *line == SEPARATOR {
                assert!(lines[i + 1].starts_with("MSG: "));
            }
        }
    }

    #[test]
    fn time_has_no_dependencies() {
        let text = full_text("builtin_interfaces/msg/Time").unwrap();
        assert!(!text.contains("MSG:"));
        assert_eq!(
            parse_fields(&text),
            vec![
                MsgField {
                    ty: "int32".into(),
                    name: "sec".into()
                },
                MsgField {
                    ty: "uint32".into(),
                    name: "nanosec".into()
                },
            ]
        );
    }

    #[test]
    fn parser_strips_comments_constants_and_defaults() {
        let fields = parse_fields(
            "# comment\n\nint32 A=3\nint32 B = 4\nuint8[8] data # bytes\nfloat64 x 1.5\nstring<=10 s\n",
        );
        assert_eq!(fields.len(), 3);
        assert_eq!(fields[0].base_type(), "uint8");
        assert_eq!(fields[0].fixed_array_len(), Some(8));
        assert_eq!(fields[1].name, "x");
        assert!(is_primitive(fields[2].base_type()));
    }

    #[test]
    fn type_names_normalise() {
        assert_eq!(
            normalize_type_name("std_msgs/Header", "x").as_deref(),
            Some("std_msgs/msg/Header")
        );
        assert_eq!(
            normalize_type_name("Frame", "can_msgs").as_deref(),
            Some("can_msgs/msg/Frame")
        );
        assert_eq!(normalize_type_name("a/b/c/d", ""), None);
        assert_eq!(normalize_type_name("", ""), None);
        assert_eq!(
            definition("evdp_msgs/RigSample"),
            definition("evdp_msgs/msg/RigSample")
        );
        assert!(definition("evdp_msgs/msg/Nope").is_none());
    }
}
