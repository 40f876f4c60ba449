//! The ROS 2 interface definitions of every type Hydra sends or receives (as ROS 2 Jazzy
//! ships them), and what is derived from them: the ros2msg schema text bags carry, and the
//! REP-2011 type hash (`RIHS01_<sha256>`) rmw_zenoh puts in keys and liveliness tokens.
//!
//! The hash follows rosidl_generator_type_description: the type's description and those of
//! every type it refers to (sorted by name), without default values, as JSON with `", "` and
//! `": "` separators, hashed with SHA-256. A service is described by its request, response and
//! event messages (the event: `service_msgs/ServiceEventInfo info`, `Request[<=1] request`,
//! `Response[<=1] response`); an action's goal, result and feedback services and messages are
//! services and messages of the `action` kind.

use std::collections::BTreeMap;

use sha2::{Digest, Sha256};

use crate::Error;

/// `.msg` texts (fields; constants and comments are allowed) by full type name.
const MESSAGES: &[(&str, &str)] = &[
    ("builtin_interfaces/msg/Time", "int32 sec\nuint32 nanosec"),
    ("builtin_interfaces/msg/Duration", "int32 sec\nuint32 nanosec"),
    (
        "std_msgs/msg/Header",
        "builtin_interfaces/Time stamp\nstring frame_id",
    ),
    (
        "sensor_msgs/msg/JointState",
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort",
    ),
    (
        "sensor_msgs/msg/Image",
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data",
    ),
    (
        "sensor_msgs/msg/CompressedImage",
        "std_msgs/Header header\nstring format\nuint8[] data",
    ),
    (
        "sensor_msgs/msg/CameraInfo",
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi",
    ),
    (
        "sensor_msgs/msg/RegionOfInterest",
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify",
    ),
    (
        "geometry_msgs/msg/Vector3",
        "float64 x\nfloat64 y\nfloat64 z",
    ),
    (
        "geometry_msgs/msg/Quaternion",
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    ),
    (
        "geometry_msgs/msg/Transform",
        "Vector3 translation\nQuaternion rotation",
    ),
    (
        "geometry_msgs/msg/TransformStamped",
        "std_msgs/Header header\nstring child_frame_id\nTransform transform",
    ),
    ("geometry_msgs/msg/Twist", "Vector3 linear\nVector3 angular"),
    (
        "tf2_msgs/msg/TFMessage",
        "geometry_msgs/TransformStamped[] transforms",
    ),
    (
        "trajectory_msgs/msg/JointTrajectory",
        "std_msgs/Header header\nstring[] joint_names\nJointTrajectoryPoint[] points",
    ),
    (
        "trajectory_msgs/msg/JointTrajectoryPoint",
        "float64[] positions\nfloat64[] velocities\nfloat64[] accelerations\nfloat64[] effort\nbuiltin_interfaces/Duration time_from_start",
    ),
    (
        "trajectory_msgs/msg/MultiDOFJointTrajectory",
        "std_msgs/Header header\nstring[] joint_names\nMultiDOFJointTrajectoryPoint[] points",
    ),
    (
        "trajectory_msgs/msg/MultiDOFJointTrajectoryPoint",
        "geometry_msgs/Transform[] transforms\ngeometry_msgs/Twist[] velocities\ngeometry_msgs/Twist[] accelerations\nbuiltin_interfaces/Duration time_from_start",
    ),
    ("unique_identifier_msgs/msg/UUID", "uint8[16] uuid"),
    (
        "diagnostic_msgs/msg/DiagnosticArray",
        "std_msgs/Header header\nDiagnosticStatus[] status",
    ),
    (
        "diagnostic_msgs/msg/DiagnosticStatus",
        "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\nstring name\nstring message\nstring hardware_id\nKeyValue[] values",
    ),
    ("diagnostic_msgs/msg/KeyValue", "string key\nstring value"),
    (
        "action_msgs/msg/GoalInfo",
        "unique_identifier_msgs/UUID goal_id\nbuiltin_interfaces/Time stamp",
    ),
    (
        "action_msgs/msg/GoalStatus",
        "int8 STATUS_UNKNOWN = 0\nint8 STATUS_ACCEPTED = 1\nint8 STATUS_EXECUTING = 2\nint8 STATUS_CANCELING = 3\nint8 STATUS_SUCCEEDED = 4\nint8 STATUS_CANCELED = 5\nint8 STATUS_ABORTED = 6\nGoalInfo goal_info\nint8 status",
    ),
    ("action_msgs/msg/GoalStatusArray", "GoalStatus[] status_list"),
    (
        "service_msgs/msg/ServiceEventInfo",
        "uint8 REQUEST_SENT = 0\nuint8 REQUEST_RECEIVED = 1\nuint8 RESPONSE_SENT = 2\nuint8 RESPONSE_RECEIVED = 3\nuint8 event_type\nbuiltin_interfaces/Time stamp\nchar[16] client_gid\nint64 sequence_number",
    ),
    (
        "control_msgs/msg/JointTolerance",
        "string name\nfloat64 position\nfloat64 velocity\nfloat64 acceleration",
    ),
    (
        "control_msgs/msg/JointComponentTolerance",
        "uint16 X_AXIS=1\nuint16 Y_AXIS=2\nuint16 Z_AXIS=3\nuint16 TRANSLATION=4\nuint16 ROTATION=5\nstring joint_name\nuint16 component\nfloat64 position\nfloat64 velocity\nfloat64 acceleration",
    ),
    (
        "control_msgs/action/FollowJointTrajectory_Goal",
        "trajectory_msgs/JointTrajectory trajectory\ntrajectory_msgs/MultiDOFJointTrajectory multi_dof_trajectory\ncontrol_msgs/JointTolerance[] path_tolerance\ncontrol_msgs/JointComponentTolerance[] component_path_tolerance\ncontrol_msgs/JointTolerance[] goal_tolerance\ncontrol_msgs/JointComponentTolerance[] component_goal_tolerance\nbuiltin_interfaces/Duration goal_time_tolerance",
    ),
    (
        "control_msgs/action/FollowJointTrajectory_Result",
        "int32 SUCCESSFUL = 0\nint32 INVALID_GOAL = -1\nint32 INVALID_JOINTS = -2\nint32 OLD_HEADER_TIMESTAMP = -3\nint32 PATH_TOLERANCE_VIOLATED = -4\nint32 GOAL_TOLERANCE_VIOLATED = -5\nint32 error_code\nstring error_string",
    ),
    (
        "control_msgs/action/FollowJointTrajectory_Feedback",
        "std_msgs/Header header\nstring[] joint_names\ntrajectory_msgs/JointTrajectoryPoint desired\ntrajectory_msgs/JointTrajectoryPoint actual\ntrajectory_msgs/JointTrajectoryPoint error\nstring[] multi_dof_joint_names\ntrajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_desired\ntrajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_actual\ntrajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_error",
    ),
    (
        "control_msgs/action/FollowJointTrajectory_FeedbackMessage",
        "unique_identifier_msgs/UUID goal_id\ncontrol_msgs/action/FollowJointTrajectory_Feedback feedback",
    ),
];

/// Services (request, response) by full type name; an action's are of the `action` kind.
const SERVICES: &[(&str, &str, &str)] = &[
    (
        "action_msgs/srv/CancelGoal",
        "action_msgs/GoalInfo goal_info",
        "int8 ERROR_NONE = 0\nint8 ERROR_REJECTED = 1\nint8 ERROR_UNKNOWN_GOAL_ID = 2\nint8 ERROR_GOAL_TERMINATED = 3\nint8 return_code\naction_msgs/GoalInfo[] goals_canceling",
    ),
    (
        "control_msgs/action/FollowJointTrajectory_SendGoal",
        "unique_identifier_msgs/UUID goal_id\ncontrol_msgs/action/FollowJointTrajectory_Goal goal",
        "bool accepted\nbuiltin_interfaces/Time stamp",
    ),
    (
        "control_msgs/action/FollowJointTrajectory_GetResult",
        "unique_identifier_msgs/UUID goal_id",
        "int8 status\ncontrol_msgs/action/FollowJointTrajectory_Result result",
    ),
];

/// type_description_interfaces/msg/FieldType ids.
mod field_type {
    pub const NESTED: u8 = 1;
    pub const BOUNDED_STRING: u8 = 21;
    pub const BOUNDED_WSTRING: u8 = 22;
    /// Added to the element's id.
    pub const ARRAY: u8 = 48;
    pub const BOUNDED_SEQUENCE: u8 = 96;
    pub const UNBOUNDED_SEQUENCE: u8 = 144;

    /// A `.msg` primitive's id (`char` is uint8 and `byte` octet, as rosidl_adapter maps them).
    pub fn primitive(name: &str) -> Option<u8> {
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
}

/// One field of a type description (type_description_interfaces/msg/Field without the
/// default value, which the hash leaves out).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Field {
    pub name: String,
    pub type_id: u8,
    pub capacity: u64,
    pub string_capacity: u64,
    /// `pkg/kind/Name` of a nested type, else empty.
    pub nested: String,
}

/// One type's description: its name and fields.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Description {
    pub type_name: String,
    pub fields: Vec<Field>,
}

/// Where the definitions come from: `msg(name)` gives a message's text, `srv(name)` a
/// service's (request, response) texts.
pub trait Definitions {
    fn msg(&self, type_name: &str) -> Option<String>;
    fn srv(&self, type_name: &str) -> Option<(String, String)>;
}

/// The definitions Hydra ships (ROS 2 Jazzy's).
pub struct Builtin;

impl Definitions for Builtin {
    fn msg(&self, type_name: &str) -> Option<String> {
        if let Some((_, t)) = MESSAGES.iter().find(|(n, _)| *n == type_name) {
            return Some(t.to_string());
        }
        // A service's request or response is a message too.
        let (srv, half) = type_name
            .strip_suffix("_Request")
            .map(|s| (s, 0))
            .or_else(|| type_name.strip_suffix("_Response").map(|s| (s, 1)))?;
        let (_, req, resp) = SERVICES.iter().find(|(n, _, _)| *n == srv)?;
        Some(if half == 0 { req } else { resp }.to_string())
    }

    fn srv(&self, type_name: &str) -> Option<(String, String)> {
        let (_, req, resp) = SERVICES.iter().find(|(n, _, _)| *n == type_name)?;
        Some((req.to_string(), resp.to_string()))
    }
}

/// The full name of a field's nested type written `base` in a definition of `package`:
/// `Name` (same package; `Header` is std_msgs'), `pkg/Name` (a message) or `pkg/kind/Name`.
fn resolve(base: &str, package: &str) -> String {
    let parts: Vec<&str> = base.split('/').collect();
    match parts.as_slice() {
        ["Header"] => "std_msgs/msg/Header".into(),
        [name] => format!("{package}/msg/{name}"),
        [pkg, name] => format!("{pkg}/msg/{name}"),
        _ => base.to_string(),
    }
}

/// A field type as written in a `.msg` (`float64[9]`, `string<=8`, `Point[<=3]`, `pkg/T[]`).
fn field(type_spec: &str, name: &str, package: &str, owner: &str) -> Result<Field, Error> {
    let bad = |why: &str| {
        Error::Other(format!(
            "type description of `{owner}`: field `{name}` of type `{type_spec}`: {why}"
        ))
    };
    let (base, array) = match type_spec.find('[') {
        Some(i) => {
            let inner = type_spec[i + 1..]
                .strip_suffix(']')
                .ok_or_else(|| bad("unclosed `[`"))?;
            (&type_spec[..i], Some(inner))
        }
        None => (type_spec, None),
    };
    let number = |s: &str| {
        s.parse::<u64>()
            .map_err(|_| bad("a bound that is not a number"))
    };
    let (base, string_capacity) = match base.split_once("<=") {
        Some((b, n)) => (b, number(n)?),
        None => (base, 0),
    };
    let (mut type_id, nested) = match field_type::primitive(base) {
        Some(_) if string_capacity > 0 => match base {
            "string" => (field_type::BOUNDED_STRING, String::new()),
            "wstring" => (field_type::BOUNDED_WSTRING, String::new()),
            _ => return Err(bad("a bound on a type that is not a string")),
        },
        Some(id) => (id, String::new()),
        None if string_capacity > 0 => return Err(bad("a bound on a type that is not a string")),
        None if base.is_empty()
            || !base
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/') =>
        {
            return Err(bad("not a type name"))
        }
        None => (field_type::NESTED, resolve(base, package)),
    };
    let mut capacity = 0;
    match array {
        None => {}
        Some("") => type_id += field_type::UNBOUNDED_SEQUENCE,
        Some(b) => match b.strip_prefix("<=") {
            Some(n) => {
                type_id += field_type::BOUNDED_SEQUENCE;
                capacity = number(n)?;
            }
            None => {
                type_id += field_type::ARRAY;
                capacity = number(b)?;
            }
        },
    }
    Ok(Field {
        name: name.to_string(),
        type_id,
        capacity,
        string_capacity,
        nested,
    })
}

/// The description of a message from its `.msg` text: constants and comments left out; a
/// message without fields gets rosidl's one `uint8 structure_needs_at_least_one_member`.
pub fn parse(type_name: &str, text: &str) -> Result<Description, Error> {
    let package = type_name.split('/').next().unwrap_or_default();
    let mut fields = Vec::new();
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or_default().trim();
        if line.is_empty() {
            continue;
        }
        let mut tokens = line.split_whitespace();
        let (Some(ty), Some(name)) = (tokens.next(), tokens.next()) else {
            return Err(Error::Other(format!(
                "type description of `{type_name}`: line `{line}` has no field name"
            )));
        };
        let rest = tokens.next().unwrap_or_default();
        if name.contains('=') || rest.starts_with('=') {
            continue; // a constant
        }
        fields.push(field(ty, name, package, type_name)?);
    }
    if fields.is_empty() {
        fields.push(field(
            "uint8",
            "structure_needs_at_least_one_member",
            package,
            type_name,
        )?);
    }
    Ok(Description {
        type_name: type_name.to_string(),
        fields,
    })
}

fn nested_field(name: &str, type_id: u8, capacity: u64, nested: String) -> Field {
    Field {
        name: name.into(),
        type_id,
        capacity,
        string_capacity: 0,
        nested,
    }
}

/// The descriptions a service adds beside its request and response: the event message and
/// the service itself.
fn service_descriptions(type_name: &str) -> [Description; 2] {
    let bounded = field_type::NESTED + field_type::BOUNDED_SEQUENCE;
    let event = Description {
        type_name: format!("{type_name}_Event"),
        fields: vec![
            nested_field(
                "info",
                field_type::NESTED,
                0,
                "service_msgs/msg/ServiceEventInfo".into(),
            ),
            nested_field("request", bounded, 1, format!("{type_name}_Request")),
            nested_field("response", bounded, 1, format!("{type_name}_Response")),
        ],
    };
    let service = Description {
        type_name: type_name.to_string(),
        fields: ["request", "response", "event"]
            .iter()
            .zip(["Request", "Response", "Event"])
            .map(|(role, suffix)| {
                nested_field(
                    &format!("{role}_message"),
                    field_type::NESTED,
                    0,
                    format!("{type_name}_{suffix}"),
                )
            })
            .collect(),
    };
    [event, service]
}

/// The individual description of `type_name` (a message, a service's request, response or
/// event, or a service).
fn individual(type_name: &str, defs: &dyn Definitions) -> Result<Description, Error> {
    if let Some(text) = defs.msg(type_name) {
        return parse(type_name, &text);
    }
    if let Some(srv) = type_name.strip_suffix("_Event") {
        if defs.srv(srv).is_some() {
            let [event, _] = service_descriptions(srv);
            return Ok(event);
        }
    }
    if defs.srv(type_name).is_some() {
        let [_, service] = service_descriptions(type_name);
        return Ok(service);
    }
    Err(Error::Other(format!(
        "no ROS 2 definition of `{type_name}` is known"
    )))
}

/// `type_name`'s description and those of every type it refers to, by name.
pub fn full(
    type_name: &str,
    defs: &dyn Definitions,
) -> Result<(Description, BTreeMap<String, Description>), Error> {
    let top = individual(type_name, defs)?;
    let mut referenced = BTreeMap::new();
    let mut queue: Vec<String> = top.fields.iter().map(|f| f.nested.clone()).collect();
    while let Some(name) = queue.pop() {
        if name.is_empty() || referenced.contains_key(&name) {
            continue;
        }
        let d = individual(&name, defs)?;
        queue.extend(d.fields.iter().map(|f| f.nested.clone()));
        referenced.insert(name, d);
    }
    Ok((top, referenced))
}

fn json_string(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 || (c as u32) > 0x7e => {
                // ensure_ascii: every other character as \uXXXX (UTF-16 units).
                let mut buf = [0u16; 2];
                for u in c.encode_utf16(&mut buf) {
                    out.push_str(&format!("\\u{u:04x}"));
                }
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

fn json_description(out: &mut String, d: &Description) {
    out.push_str("{\"type_name\": ");
    json_string(out, &d.type_name);
    out.push_str(", \"fields\": [");
    for (i, f) in d.fields.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        out.push_str("{\"name\": ");
        json_string(out, &f.name);
        out.push_str(&format!(
            ", \"type\": {{\"type_id\": {}, \"capacity\": {}, \"string_capacity\": {}, \"nested_type_name\": ",
            f.type_id, f.capacity, f.string_capacity
        ));
        json_string(out, &f.nested);
        out.push_str("}}");
    }
    out.push_str("]}");
}

/// The text REP-2011 hashes: the full description as rosidl's JSON.
pub fn hashable_json(type_name: &str, defs: &dyn Definitions) -> Result<String, Error> {
    let (top, referenced) = full(type_name, defs)?;
    let mut out = String::from("{\"type_description\": ");
    json_description(&mut out, &top);
    out.push_str(", \"referenced_type_descriptions\": [");
    for (i, d) in referenced.values().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        json_description(&mut out, d);
    }
    out.push_str("]}");
    Ok(out)
}

/// `RIHS01_<sha256>` of a type described by `defs`.
pub fn type_hash_with(type_name: &str, defs: &dyn Definitions) -> Result<String, Error> {
    let json = hashable_json(type_name, defs)?;
    let digest = Sha256::digest(json.as_bytes());
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    Ok(format!("RIHS01_{hex}"))
}

/// Every message type Hydra has a definition of.
pub fn message_types() -> impl Iterator<Item = &'static str> {
    MESSAGES.iter().map(|(n, _)| *n)
}

/// Every service type Hydra has a definition of (an action's included).
pub fn service_types() -> impl Iterator<Item = &'static str> {
    SERVICES.iter().map(|(n, _, _)| *n)
}

/// `RIHS01_<sha256>` of a message or service type Hydra uses (computed once per type: every
/// put key and service call asks).
pub fn type_hash(type_name: &str) -> Result<String, Error> {
    static DONE: std::sync::OnceLock<std::sync::Mutex<BTreeMap<String, String>>> =
        std::sync::OnceLock::new();
    let done = DONE.get_or_init(Default::default);
    if let Some(h) = done.lock().expect("hash cache").get(type_name) {
        return Ok(h.clone());
    }
    let h = type_hash_with(type_name, &Builtin)?;
    done.lock()
        .expect("hash cache")
        .insert(type_name.to_string(), h.clone());
    Ok(h)
}

/// The ros2msg schema of a message type Hydra uses, as rosbag2 writes it in MCAP: the type's
/// text, then each type it uses (first use first) after a line of 80 `=` and `MSG: pkg/Name`.
pub fn schema_text(type_name: &str) -> Result<String, Error> {
    let defs = Builtin;
    let text = defs
        .msg(type_name)
        .ok_or_else(|| Error::Other(format!("no ROS 2 definition of `{type_name}` is known")))?;
    let mut out = text.clone();
    let mut seen = vec![type_name.to_string()];
    let mut stack: Vec<String> = parse(type_name, &text)?
        .fields
        .into_iter()
        .rev()
        .map(|f| f.nested)
        .collect();
    while let Some(name) = stack.pop() {
        if name.is_empty() || seen.contains(&name) {
            continue;
        }
        let text = defs
            .msg(&name)
            .ok_or_else(|| Error::Other(format!("no ROS 2 definition of `{name}` is known")))?;
        let short = match name.split('/').collect::<Vec<_>>().as_slice() {
            [pkg, "msg", n] => format!("{pkg}/{n}"),
            _ => name.clone(),
        };
        out.push_str(&format!("\n{}\nMSG: {short}\n{text}", "=".repeat(80)));
        stack.extend(
            parse(&name, &text)?
                .fields
                .into_iter()
                .rev()
                .map(|f| f.nested),
        );
        seen.push(name);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ROS 2 Jazzy's published hashes (share/<pkg>/msg/<Name>.json of the installed packages;
    /// action_msgs' as rmw_zenoh keys on Jazzy carry them).
    const JAZZY: &[(&str, &str)] = &[
        (
            "sensor_msgs/msg/JointState",
            "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
        ),
        (
            "sensor_msgs/msg/Image",
            "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
        ),
        (
            "sensor_msgs/msg/CompressedImage",
            "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a",
        ),
        (
            "sensor_msgs/msg/CameraInfo",
            "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
        ),
        (
            "tf2_msgs/msg/TFMessage",
            "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
        ),
        (
            "builtin_interfaces/msg/Time",
            "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
        ),
        (
            "action_msgs/msg/GoalStatusArray",
            "RIHS01_6c1684b00f177d37438febe6e709fc4e2b0d4248dca4854946f9ed8b30cda83e",
        ),
        (
            "action_msgs/srv/CancelGoal",
            "RIHS01_573d8b0a534451d7bc2ac8c5ffde8ac14b8593b7001175d0cd6516dcbeb8689a",
        ),
        (
            "diagnostic_msgs/msg/DiagnosticArray",
            "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
        ),
    ];

    #[test]
    fn computed_hashes_equal_the_published_ones() {
        for (t, h) in JAZZY {
            assert_eq!(type_hash(t).unwrap(), *h, "{t}");
        }
    }

    struct One(&'static str, &'static str);
    impl Definitions for One {
        fn msg(&self, t: &str) -> Option<String> {
            (t == self.0).then(|| self.1.to_string())
        }
        fn srv(&self, _: &str) -> Option<(String, String)> {
            None
        }
    }

    #[test]
    fn std_msgs_string_and_an_empty_message() {
        assert_eq!(
            type_hash_with(
                "std_msgs/msg/String",
                &One("std_msgs/msg/String", "string data")
            )
            .unwrap(),
            "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        let d = parse("std_msgs/msg/Empty", "# nothing\n").unwrap();
        assert_eq!(d.fields[0].name, "structure_needs_at_least_one_member");
        assert_eq!(d.fields[0].type_id, 3);
    }

    #[test]
    fn field_types() {
        let f = |s: &str| field(s, "x", "pkg", "pkg/msg/T").unwrap();
        assert_eq!((f("float64[9]").type_id, f("float64[9]").capacity), (59, 9));
        assert_eq!((f("uint8[<=4]").type_id, f("uint8[<=4]").capacity), (99, 4));
        assert_eq!(f("string[]").type_id, 161);
        let s = f("string<=8[<=2]");
        assert_eq!((s.type_id, s.string_capacity, s.capacity), (21 + 96, 8, 2));
        assert_eq!(f("Point[]").nested, "pkg/msg/Point");
        assert_eq!(f("Header").nested, "std_msgs/msg/Header");
        assert_eq!(f("a/b/C").nested, "a/b/C");
        for bad in ["float64[", "uint8<=3", "float64[x]", "[3]", "a-b", "T[<=]"] {
            assert!(field(bad, "x", "pkg", "pkg/msg/T").is_err(), "{bad}");
        }
        assert!(type_hash("nobody/msg/Knows").is_err());
    }

    #[test]
    fn every_type_hydra_uses_has_a_hash_and_messages_a_schema() {
        for (t, _) in MESSAGES {
            type_hash(t).unwrap();
            schema_text(t).unwrap();
        }
        for (t, _, _) in SERVICES {
            type_hash(t).unwrap();
        }
        let s = schema_text("sensor_msgs/msg/JointState").unwrap();
        assert!(s.starts_with("std_msgs/Header header\n"), "{s}");
        assert!(
            s.contains("\nMSG: std_msgs/Header\n")
                && s.contains("\nMSG: builtin_interfaces/Time\n")
        );
        assert_eq!(s.matches("MSG: ").count(), 2);
    }
}
