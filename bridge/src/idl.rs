//! The ROS 2 message definitions the bridge publishes and their RIHS01 type
//! hashes (REP-2011, "type description hashing"), computed here from the
//! definitions rather than typed in.
//!
//! The definitions are the ROS 2 Jazzy `.msg` files' field and constant lines,
//! kept in `bridge/msg/<package>/<Type>.msg` and compiled in. A hash is the
//! SHA-256 of the type's *type description* (its fields and, sorted by name,
//! the descriptions of every type it refers to, directly or not) written as
//! JSON the way `rosidl_generator_type_description` writes it: Python's
//! `json.dumps` with its default separators (`", "`, `": "`), keys in the order
//! `type_name`, `fields` / `name`, `type` / `type_id`, `capacity`,
//! `string_capacity`, `nested_type_name`, no default values and no constants.
//! The hash goes on the wire as `RIHS01_<64 hex digits>`, in rmw_zenoh's key
//! expressions and liveliness tokens (`keys.rs`).
//!
//! Services (`bridge/msg/<package>/<Type>.srv`, request and response halves
//! split by a `---` line) are described as rosidl describes them (REP-2011,
//! "Services and Actions"): `pkg/srv/Type` has three nested fields,
//! `request_message` (`pkg/srv/Type_Request`), `response_message`
//! (`pkg/srv/Type_Response`) and `event_message` (`pkg/srv/Type_Event`:
//! `service_msgs/msg/ServiceEventInfo info`, `Type_Request[<=1] request`,
//! `Type_Response[<=1] response`); a half without fields gets rosidl's
//! placeholder `uint8 structure_needs_at_least_one_member`. The service's
//! hash is the one rmw_zenoh puts in a service's key and `SS` token.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use sha2::{Digest, Sha256};

/// One compiled-in definition: (`package/msg/Type`, the `.msg` text).
macro_rules! msg {
    ($pkg:literal, $name:literal) => {
        (
            concat!($pkg, "/msg/", $name),
            include_str!(concat!("../msg/", $pkg, "/", $name, ".msg")),
        )
    };
}

/// Every definition this crate knows: the published types and all they refer to.
const DEFINITIONS: &[(&str, &str)] = &[
    msg!("builtin_interfaces", "Duration"),
    msg!("builtin_interfaces", "Time"),
    msg!("diagnostic_msgs", "DiagnosticArray"),
    msg!("diagnostic_msgs", "DiagnosticStatus"),
    msg!("diagnostic_msgs", "KeyValue"),
    msg!("geometry_msgs", "Point"),
    msg!("geometry_msgs", "Pose"),
    msg!("geometry_msgs", "PoseWithCovariance"),
    msg!("geometry_msgs", "PoseWithCovarianceStamped"),
    msg!("geometry_msgs", "Quaternion"),
    msg!("geometry_msgs", "Transform"),
    msg!("geometry_msgs", "TransformStamped"),
    msg!("geometry_msgs", "Twist"),
    msg!("geometry_msgs", "TwistWithCovariance"),
    msg!("geometry_msgs", "Vector3"),
    msg!("nav_msgs", "MapMetaData"),
    msg!("nav_msgs", "OccupancyGrid"),
    msg!("nav_msgs", "Odometry"),
    msg!("sensor_msgs", "CompressedImage"),
    msg!("sensor_msgs", "LaserScan"),
    msg!("sensor_msgs", "PointCloud2"),
    msg!("sensor_msgs", "PointField"),
    msg!("std_msgs", "ColorRGBA"),
    msg!("std_msgs", "Header"),
    msg!("std_msgs", "String"),
    msg!("tf2_msgs", "TFMessage"),
    msg!("visualization_msgs", "Marker"),
    msg!("visualization_msgs", "MarkerArray"),
    msg!("visualization_msgs", "MeshFile"),
    msg!("visualization_msgs", "UVCoordinate"),
    msg!("service_msgs", "ServiceEventInfo"),
];

/// Every compiled-in service definition: (`package/srv/Type`, the `.srv` text).
const SERVICES: &[(&str, &str)] = &[(
    "std_srvs/srv/Trigger",
    include_str!("../msg/std_srvs/Trigger.srv"),
)];

/// The field rosidl gives a structure that has none (an empty request).
const PLACEHOLDER_FIELD: &str = "structure_needs_at_least_one_member";

/// What went wrong reading a definition or describing a type.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum IdlError {
    /// A type this crate has no definition of.
    #[error("no definition of {0} (known: bridge/msg/<package>/<Type>.msg)")]
    Unknown(String),
    /// A line of a definition that does not parse.
    #[error("{type_name}.{} line {line}: {message}: {text:?}", file_kind(.type_name))]
    Syntax {
        /// `package/msg/Type` or `package/srv/Type`.
        type_name: String,
        /// 1-based line number.
        line: usize,
        /// The line.
        text: String,
        /// What is wrong.
        message: String,
    },
}

/// The definition file's kind of a type (`msg` or `srv`), for messages.
fn file_kind(type_name: &str) -> &'static str {
    if type_name.contains("/srv/") {
        "srv"
    } else {
        "msg"
    }
}

/// `type_description_interfaces/msg/FieldType` ids of the scalar types.
fn primitive_id(name: &str) -> Option<u8> {
    Some(match name {
        "int8" => 2,
        "uint8" | "char" => 3,
        "int16" => 4,
        "uint16" => 5,
        "int32" => 6,
        "uint32" => 7,
        "int64" => 8,
        "uint64" => 9,
        "float32" => 10,
        "float64" => 11,
        "bool" => 15,
        "byte" => 16,
        "string" => 17,
        "wstring" => 18,
        _ => return None,
    })
}

/// `FieldType.NESTED_TYPE`.
const NESTED_TYPE: u8 = 1;
/// `FieldType` id offsets of the collection kinds.
const ARRAY_OFFSET: u8 = 48;
const BOUNDED_SEQUENCE_OFFSET: u8 = 96;
const UNBOUNDED_SEQUENCE_OFFSET: u8 = 144;
/// `BOUNDED_STRING` / `BOUNDED_WSTRING` in place of `STRING` / `WSTRING`.
const BOUNDED_STRING_SHIFT: u8 = 4;

/// A field's type as a type description holds it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldType {
    /// `FieldType` id (scalar id plus the collection offset).
    pub type_id: u8,
    /// Array size or sequence bound; 0 when neither.
    pub capacity: u64,
    /// Bound of a bounded string; 0 otherwise.
    pub string_capacity: u64,
    /// `package/msg/Type` of a nested type, else empty.
    pub nested_type_name: String,
}

/// A field of a type description.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    /// Its name.
    pub name: String,
    /// Its type.
    pub field_type: FieldType,
}

/// The fields of one type (constants and defaults are not part of it).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TypeDescription {
    /// `package/msg/Type`.
    pub type_name: String,
    /// In definition order.
    pub fields: Vec<Field>,
}

fn definition(type_name: &str) -> Result<&'static str, IdlError> {
    DEFINITIONS
        .iter()
        .find(|(n, _)| *n == type_name)
        .map(|(_, text)| *text)
        .ok_or_else(|| IdlError::Unknown(type_name.to_string()))
}

fn service_definition(service: &str) -> Option<&'static str> {
    SERVICES
        .iter()
        .find(|(n, _)| *n == service)
        .map(|(_, text)| *text)
}

/// A field of nested type `type_name`, with a collection `offset` (0 for
/// none) and `capacity`.
fn nested_field(name: &str, type_name: &str, offset: u8, capacity: u64) -> Field {
    Field {
        name: name.to_string(),
        field_type: FieldType {
            type_id: NESTED_TYPE + offset,
            capacity,
            string_capacity: 0,
            nested_type_name: type_name.to_string(),
        },
    }
}

/// The description of one type (no referenced ones): a message from its
/// `.msg`, a service, or a service's `_Request`, `_Response` or `_Event`.
fn description_of(type_name: &str) -> Result<TypeDescription, IdlError> {
    if !type_name.contains("/srv/") {
        return parse(type_name, definition(type_name)?);
    }
    let unknown = || IdlError::Unknown(type_name.to_string());
    if let Some(text) = service_definition(type_name) {
        // Checks that both halves parse before describing the service.
        let _ = split_service(type_name, text)?;
        return Ok(TypeDescription {
            type_name: type_name.to_string(),
            fields: vec![
                nested_field("request_message", &format!("{type_name}_Request"), 0, 0),
                nested_field("response_message", &format!("{type_name}_Response"), 0, 0),
                nested_field("event_message", &format!("{type_name}_Event"), 0, 0),
            ],
        });
    }
    let (service, part) = type_name.rsplit_once('_').ok_or_else(unknown)?;
    let text = service_definition(service).ok_or_else(unknown)?;
    let (request, response) = split_service(service, text)?;
    match part {
        "Request" => Ok(request),
        "Response" => Ok(response),
        "Event" => Ok(TypeDescription {
            type_name: type_name.to_string(),
            fields: vec![
                nested_field("info", "service_msgs/msg/ServiceEventInfo", 0, 0),
                nested_field(
                    "request",
                    &format!("{service}_Request"),
                    BOUNDED_SEQUENCE_OFFSET,
                    1,
                ),
                nested_field(
                    "response",
                    &format!("{service}_Response"),
                    BOUNDED_SEQUENCE_OFFSET,
                    1,
                ),
            ],
        }),
        _ => Err(unknown()),
    }
}

/// A `.srv` text's request and response halves, as `pkg/srv/Type_Request`
/// and `pkg/srv/Type_Response` (nested names without a package resolve to
/// the service's package, as rosidl reads them).
fn split_service(
    service: &str,
    text: &str,
) -> Result<(TypeDescription, TypeDescription), IdlError> {
    let mut halves = Vec::new();
    let mut current = String::new();
    let mut first_line = 1;
    let mut starts = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim() == "---" {
            halves.push(std::mem::take(&mut current));
            starts.push(first_line);
            first_line = i + 2;
        } else {
            current.push_str(line);
            current.push('\n');
        }
    }
    halves.push(current);
    starts.push(first_line);
    if halves.len() != 2 {
        return Err(IdlError::Syntax {
            type_name: service.to_string(),
            line: 1,
            text: String::new(),
            message: format!(
                "a .srv has exactly one `---` line between request and response, found {}",
                halves.len() - 1
            ),
        });
    }
    let package = service.split('/').next().unwrap_or_default();
    let mut out = Vec::new();
    for ((half, start), suffix) in halves.iter().zip(&starts).zip(["Request", "Response"]) {
        let name = format!("{service}_{suffix}");
        let mut d = parse_in(&name, package, half).map_err(|e| match e {
            // Line numbers of the whole .srv file, not of the half.
            IdlError::Syntax {
                line,
                text,
                message,
                ..
            } => IdlError::Syntax {
                type_name: service.to_string(),
                line: line + start - 1,
                text,
                message,
            },
            other => other,
        })?;
        if d.fields.is_empty() {
            d.fields.push(placeholder());
        }
        out.push(d);
    }
    let response = out
        .pop()
        .ok_or_else(|| IdlError::Unknown(service.to_string()))?;
    let request = out
        .pop()
        .ok_or_else(|| IdlError::Unknown(service.to_string()))?;
    Ok((request, response))
}

/// Parses one `.msg` definition's fields. `package` resolves names without
/// one (`Header` is `std_msgs/Header`, as rosidl reads it).
pub fn parse(type_name: &str, text: &str) -> Result<TypeDescription, IdlError> {
    let package = type_name.split('/').next().unwrap_or_default();
    let mut d = parse_in(type_name, package, text)?;
    if d.fields.is_empty() {
        d.fields.push(placeholder());
    }
    Ok(d)
}

/// rosidl's field of an empty structure (`std_msgs/msg/Empty`, an empty
/// service request).
fn placeholder() -> Field {
    Field {
        name: PLACEHOLDER_FIELD.to_string(),
        field_type: FieldType {
            type_id: primitive_id("uint8").unwrap_or(3),
            capacity: 0,
            string_capacity: 0,
            nested_type_name: String::new(),
        },
    }
}

fn parse_in(type_name: &str, package: &str, text: &str) -> Result<TypeDescription, IdlError> {
    let mut fields = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or_default().trim();
        if line.is_empty() {
            continue;
        }
        let syntax = |message: &str| IdlError::Syntax {
            type_name: type_name.to_string(),
            line: i + 1,
            text: raw.to_string(),
            message: message.to_string(),
        };
        let mut parts = line.split_whitespace();
        let (Some(ty), Some(name)) = (parts.next(), parts.next()) else {
            return Err(syntax("expected `TYPE NAME`"));
        };
        // A constant (`uint8 A=1`, `uint8 A = 1`): not part of the description.
        if name.contains('=') || parts.next().is_some_and(|rest| rest.starts_with('=')) {
            continue;
        }
        fields.push(Field {
            name: name.to_string(),
            field_type: field_type(ty, package).map_err(|m| syntax(&m))?,
        });
    }
    Ok(TypeDescription {
        type_name: type_name.to_string(),
        fields,
    })
}

fn field_type(ty: &str, package: &str) -> Result<FieldType, String> {
    let (base, collection) = match ty.find('[') {
        Some(at) => {
            let inner = ty[at + 1..]
                .strip_suffix(']')
                .ok_or_else(|| "unclosed `[`".to_string())?;
            (&ty[..at], Some(inner))
        }
        None => (ty, None),
    };
    let number = |s: &str| s.parse::<u64>().map_err(|_| format!("{s:?} is not a size"));
    let (scalar, string_capacity, nested) = match base.split_once("<=") {
        Some((s, bound)) if s == "string" || s == "wstring" => {
            let id = primitive_id(s).unwrap_or_default() + BOUNDED_STRING_SHIFT;
            (id, number(bound)?, String::new())
        }
        Some(_) => return Err("only strings take a `<=` bound".into()),
        None => match primitive_id(base) {
            Some(id) => (id, 0, String::new()),
            None => {
                let nested = match base.split_once('/') {
                    Some((p, n)) => format!("{p}/msg/{n}"),
                    None if base == "Header" => "std_msgs/msg/Header".to_string(),
                    None => format!("{package}/msg/{base}"),
                };
                (NESTED_TYPE, 0, nested)
            }
        },
    };
    let (offset, capacity) = match collection {
        None => (0, 0),
        Some("") => (UNBOUNDED_SEQUENCE_OFFSET, 0),
        Some(b) => match b.strip_prefix("<=") {
            Some(bound) => (BOUNDED_SEQUENCE_OFFSET, number(bound)?),
            None => (ARRAY_OFFSET, number(b)?),
        },
    };
    Ok(FieldType {
        type_id: scalar + offset,
        capacity,
        string_capacity,
        nested_type_name: nested,
    })
}

/// The description of `type_name` and of every type it refers to, sorted by
/// name (REP-2011's `referenced_type_descriptions`).
pub fn describe(type_name: &str) -> Result<(TypeDescription, Vec<TypeDescription>), IdlError> {
    let main = description_of(type_name)?;
    let mut referenced = BTreeMap::new();
    let mut todo: Vec<String> = nested_names(&main);
    while let Some(name) = todo.pop() {
        if referenced.contains_key(&name) {
            continue;
        }
        let d = description_of(&name)?;
        todo.extend(nested_names(&d));
        referenced.insert(name, d);
    }
    Ok((main, referenced.into_values().collect()))
}

fn nested_names(d: &TypeDescription) -> Vec<String> {
    d.fields
        .iter()
        .filter(|f| !f.field_type.nested_type_name.is_empty())
        .map(|f| f.field_type.nested_type_name.clone())
        .collect()
}

/// A JSON string as Python's `json.dumps(ensure_ascii=True)` writes it.
fn json_string(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            c if (c as u32) < 0x20 || (c as u32) > 0x7e => {
                let mut buf = [0u16; 2];
                for unit in c.encode_utf16(&mut buf) {
                    let _ = write!(out, "\\u{unit:04x}");
                }
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

fn json_description(out: &mut String, d: &TypeDescription) {
    out.push_str("{\"type_name\": ");
    json_string(out, &d.type_name);
    out.push_str(", \"fields\": [");
    for (i, f) in d.fields.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        out.push_str("{\"name\": ");
        json_string(out, &f.name);
        let t = &f.field_type;
        let _ = write!(
            out,
            ", \"type\": {{\"type_id\": {}, \"capacity\": {}, \"string_capacity\": {}, \"nested_type_name\": ",
            t.type_id, t.capacity, t.string_capacity
        );
        json_string(out, &t.nested_type_name);
        out.push_str("}}");
    }
    out.push_str("]}");
}

/// The JSON text that is hashed for `type_name`.
pub fn hashable_json(type_name: &str) -> Result<String, IdlError> {
    let (main, referenced) = describe(type_name)?;
    let mut out = String::from("{\"type_description\": ");
    json_description(&mut out, &main);
    out.push_str(", \"referenced_type_descriptions\": [");
    for (i, d) in referenced.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        json_description(&mut out, d);
    }
    out.push_str("]}");
    Ok(out)
}

/// `RIHS01_<sha256 of the type description, hex>` of `type_name`
/// (`sensor_msgs/msg/LaserScan`).
pub fn type_hash(type_name: &str) -> Result<String, IdlError> {
    let digest = Sha256::digest(hashable_json(type_name)?.as_bytes());
    let mut out = String::with_capacity(7 + 64);
    out.push_str("RIHS01_");
    for b in digest {
        let _ = write!(out, "{b:02x}");
    }
    Ok(out)
}

/// The DDS type name rmw_zenoh puts in keys: `sensor_msgs::msg::dds_::LaserScan_`.
pub fn dds_type_name(type_name: &str) -> String {
    let mut parts = type_name.rsplitn(2, '/');
    let name = parts.next().unwrap_or_default();
    let scope = parts.next().unwrap_or_default().replace('/', "::");
    format!("{scope}::dds_::{name}_")
}

/// Every compiled-in type name (messages, then services).
pub fn known_types() -> impl Iterator<Item = &'static str> {
    DEFINITIONS.iter().chain(SERVICES.iter()).map(|(n, _)| *n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn field_types_follow_type_description_interfaces() {
        let t = field_type("float64[36]", "geometry_msgs").unwrap();
        assert_eq!((t.type_id, t.capacity), (11 + 48, 36));
        let t = field_type("geometry_msgs/Point[]", "x").unwrap();
        assert_eq!(t.type_id, 1 + 144);
        assert_eq!(t.nested_type_name, "geometry_msgs/msg/Point");
        let t = field_type("string<=8[<=4]", "x").unwrap();
        assert_eq!((t.type_id, t.capacity, t.string_capacity), (21 + 96, 4, 8));
        assert_eq!(
            field_type("Header", "x").unwrap().nested_type_name,
            "std_msgs/msg/Header"
        );
        assert!(field_type("float64[x]", "x").is_err());
    }

    #[test]
    fn a_bad_line_names_the_type_and_line() {
        let err = parse("x/msg/Y", "int32 a\nfloat64\n").unwrap_err();
        assert_eq!(
            err.to_string(),
            "x/msg/Y.msg line 2: expected `TYPE NAME`: \"float64\""
        );
    }

    #[test]
    fn header_json_is_python_json_dumps() {
        // The shape rosidl_generator_type_description hashes (REP-2011).
        assert_eq!(
            hashable_json("std_msgs/msg/Header").unwrap(),
            "{\"type_description\": {\"type_name\": \"std_msgs/msg/Header\", \"fields\": [\
             {\"name\": \"stamp\", \"type\": {\"type_id\": 1, \"capacity\": 0, \"string_capacity\": 0, \
             \"nested_type_name\": \"builtin_interfaces/msg/Time\"}}, {\"name\": \"frame_id\", \"type\": \
             {\"type_id\": 17, \"capacity\": 0, \"string_capacity\": 0, \"nested_type_name\": \"\"}}]}, \
             \"referenced_type_descriptions\": [{\"type_name\": \"builtin_interfaces/msg/Time\", \"fields\": \
             [{\"name\": \"sec\", \"type\": {\"type_id\": 6, \"capacity\": 0, \"string_capacity\": 0, \
             \"nested_type_name\": \"\"}}, {\"name\": \"nanosec\", \"type\": {\"type_id\": 7, \"capacity\": 0, \
             \"string_capacity\": 0, \"nested_type_name\": \"\"}}]}]}"
        );
    }

    #[test]
    fn constants_with_or_without_spaces_are_left_out() {
        let d = parse("x/msg/Y", "uint8 A=1\nuint8 B = 2\nuint8 c\n").unwrap();
        let names: Vec<&str> = d.fields.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["c"]);
    }

    #[test]
    fn a_service_is_described_as_rosidl_describes_it() {
        let (main, referenced) = describe("std_srvs/srv/Trigger").unwrap();
        let names: Vec<&str> = main.fields.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            names,
            ["request_message", "response_message", "event_message"]
        );
        let refs: Vec<&str> = referenced.iter().map(|d| d.type_name.as_str()).collect();
        assert_eq!(
            refs,
            [
                "builtin_interfaces/msg/Time",
                "service_msgs/msg/ServiceEventInfo",
                "std_srvs/srv/Trigger_Event",
                "std_srvs/srv/Trigger_Request",
                "std_srvs/srv/Trigger_Response"
            ]
        );
        // The empty request gets rosidl's placeholder byte.
        assert_eq!(referenced[3].fields[0].name, PLACEHOLDER_FIELD);
        assert_eq!(referenced[3].fields[0].field_type.type_id, 3);
        // The event holds at most one request and one response.
        let event = &referenced[2].fields;
        assert_eq!(
            (event[1].field_type.type_id, event[1].field_type.capacity),
            (97, 1)
        );
        assert_eq!(
            dds_type_name("std_srvs/srv/Trigger"),
            "std_srvs::srv::dds_::Trigger_"
        );
    }

    #[test]
    fn a_srv_without_its_separator_is_refused() {
        let err = split_service("x/srv/Y", "int32 a\n").unwrap_err();
        assert!(err.to_string().contains("exactly one `---`"), "{err}");
        let err = split_service("x/srv/Y", "int32 a\n---\nfloat64\n").unwrap_err();
        assert_eq!(
            err.to_string(),
            "x/srv/Y.srv line 3: expected `TYPE NAME`: \"float64\""
        );
    }

    #[test]
    fn dds_names() {
        assert_eq!(
            dds_type_name("sensor_msgs/msg/LaserScan"),
            "sensor_msgs::msg::dds_::LaserScan_"
        );
    }

    #[test]
    fn every_definition_describes() {
        for t in known_types() {
            describe(t).unwrap_or_else(|e| panic!("{t}: {e}"));
        }
        assert!(matches!(describe("x/msg/Nope"), Err(IdlError::Unknown(_))));
    }
}
