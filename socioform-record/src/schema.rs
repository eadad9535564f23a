//! JSON Schemas of the recorded messages, in Foxglove's `jsonschema` schema encoding:
//! one per SPEC §4 message type (written from `socioform_wire::msg`; a unit test
//! checks each against an encoded message), and the Foxglove types the scene and
//! camera channels use.

use serde_json::{json, Map, Value};

use crate::topic::Group;

fn object(title: &str, fields: &[(&str, Value)]) -> Value {
    let mut props = Map::new();
    for (name, t) in fields {
        props.insert((*name).to_string(), t.clone());
    }
    let required: Vec<&str> = fields.iter().map(|(n, _)| *n).collect();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": props,
        "required": required,
    })
}

fn num(d: &str) -> Value {
    json!({"type": "number", "description": d})
}
fn int(d: &str) -> Value {
    json!({"type": "integer", "minimum": 0, "description": d})
}
fn text(d: &str) -> Value {
    json!({"type": "string", "description": d})
}

/// The JSON Schema of a key group's messages.
pub fn of_group(g: Group) -> Value {
    let schema = int("schema version of the socioform wire");
    let stamp = num("seconds: simulated time when a simulation clock runs, else Unix time");
    let id = int("robot id");
    let title = g.schema_name();
    match g {
        Group::RobotPose => object(
            title,
            &[
                ("schema", schema),
                ("stamp", stamp),
                ("id", id),
                ("x", num("m, world frame")),
                ("y", num("m, world frame")),
                ("theta", num("heading, rad")),
                ("vx", num("m/s")),
                ("vy", num("m/s")),
                ("quality", num("0 (useless) to 1 (certain)")),
            ],
        ),
        Group::ObstaclePose => object(
            title,
            &[
                ("schema", schema),
                ("stamp", stamp),
                ("id", int("obstacle id")),
                ("x", num("m")),
                ("y", num("m")),
                ("radius", num("m")),
            ],
        ),
        Group::VcState => object(
            title,
            &[
                ("schema", schema),
                ("stamp", stamp),
                ("group", text("group name")),
                ("x", num("m")),
                ("y", num("m")),
                ("heading", num("rad")),
                ("vx", num("m/s")),
                ("vy", num("m/s")),
                ("yaw_rate", num("rad/s")),
                ("finished", json!({"type": "boolean"})),
            ],
        ),
        Group::Reference => object(
            title,
            &[
                ("schema", schema),
                ("stamp", stamp),
                ("group", text("group name")),
                ("id", id),
                ("x", num("r_i^d, m")),
                ("y", num("r_i^d, m")),
                ("vx", num("ṙ_i^d, m/s")),
                ("vy", num("ṙ_i^d, m/s")),
            ],
        ),
        Group::RobotState => object(
            title,
            &[
                ("schema", schema),
                ("stamp", stamp),
                ("id", id),
                ("x", num("pose used, m")),
                ("y", num("pose used, m")),
                ("theta", num("pose used, rad")),
                ("ex", num("r_i − r_i^d, m")),
                ("ey", num("r_i − r_i^d, m")),
                ("vx", num("velocity the step follows, m/s")),
                ("vy", num("velocity the step follows, m/s")),
                ("ix", num("ṙ_i^d, m/s")),
                ("iy", num("ṙ_i^d, m/s")),
                ("mode", text("tracking, holding, blind, degraded, waiting")),
                (
                    "neighbours_heard",
                    json!({"type": "array", "items": {"type": "integer"}}),
                ),
                ("dropped", int("messages dropped so far")),
            ],
        ),
        Group::StepCmd => object(
            title,
            &[
                ("schema", schema),
                ("stamp", stamp),
                ("id", id),
                ("step_x", num("m, robot frame")),
                ("step_y", num("m, robot frame")),
                ("step_theta", num("rad")),
                ("period", num("s")),
                ("answers", num("stamp of the pose answered, s")),
            ],
        ),
        Group::Truth => object(
            title,
            &[
                ("schema", schema),
                ("stamp", stamp),
                ("id", id),
                ("x", num("m")),
                ("y", num("m")),
                ("theta", num("rad")),
                ("vx", num("m/s")),
                ("vy", num("m/s")),
            ],
        ),
        Group::Clock => object(
            title,
            &[
                ("schema", schema),
                ("stamp", stamp),
                ("time_scale", num("simulated s per wall s")),
                ("running", json!({"type": "boolean"})),
            ],
        ),
    }
}

fn time() -> Value {
    json!({"type": "object", "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
    }})
}
fn vector3() -> Value {
    json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}})
}
fn quaternion() -> Value {
    json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"},
        "z": {"type": "number"}, "w": {"type": "number"}}})
}
fn pose() -> Value {
    json!({"type": "object", "properties": {"position": vector3(), "orientation": quaternion()}})
}
fn color() -> Value {
    json!({"type": "object", "properties": {
        "r": {"type": "number"}, "g": {"type": "number"},
        "b": {"type": "number"}, "a": {"type": "number"}}})
}
fn array_of(item: Value) -> Value {
    json!({"type": "array", "items": item})
}

/// `foxglove.SceneUpdate`: the parts the scene channel uses (cylinders, arrows,
/// lines, texts, deletions).
pub fn scene_update() -> Value {
    let cylinder = json!({"type": "object", "properties": {
        "pose": pose(), "size": vector3(),
        "bottom_scale": {"type": "number"}, "top_scale": {"type": "number"},
        "color": color()}});
    let arrow = json!({"type": "object", "properties": {
        "pose": pose(), "shaft_length": {"type": "number"}, "shaft_diameter": {"type": "number"},
        "head_length": {"type": "number"}, "head_diameter": {"type": "number"}, "color": color()}});
    let line = json!({"type": "object", "properties": {
        "type": {"type": "integer", "description": "0 strip, 1 loop, 2 list"},
        "pose": pose(), "thickness": {"type": "number"},
        "scale_invariant": {"type": "boolean"}, "points": array_of(vector3()),
        "color": color(), "colors": array_of(color()), "indices": array_of(json!({"type": "integer"}))}});
    let text = json!({"type": "object", "properties": {
        "pose": pose(), "billboard": {"type": "boolean"}, "font_size": {"type": "number"},
        "scale_invariant": {"type": "boolean"}, "color": color(), "text": {"type": "string"}}});
    let entity = json!({"type": "object", "properties": {
        "timestamp": time(), "frame_id": {"type": "string"}, "id": {"type": "string"},
        "lifetime": {"type": "object", "properties": {
            "sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "frame_locked": {"type": "boolean"},
        "metadata": array_of(json!({"type": "object", "properties": {
            "key": {"type": "string"}, "value": {"type": "string"}}})),
        "arrows": array_of(arrow), "cubes": array_of(json!({"type": "object"})),
        "spheres": array_of(json!({"type": "object"})), "cylinders": array_of(cylinder),
        "lines": array_of(line), "triangles": array_of(json!({"type": "object"})),
        "texts": array_of(text), "models": array_of(json!({"type": "object"}))}});
    let deletion = json!({"type": "object", "properties": {
        "timestamp": time(), "type": {"type": "integer", "description": "0 matching id, 1 all"},
        "id": {"type": "string"}}});
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "foxglove.SceneUpdate",
        "type": "object",
        "properties": {"deletions": array_of(deletion), "entities": array_of(entity)},
    })
}

/// `foxglove.CompressedImage`.
pub fn compressed_image() -> Value {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "foxglove.CompressedImage",
        "type": "object",
        "properties": {
            "timestamp": time(),
            "frame_id": {"type": "string"},
            "data": {"type": "string", "contentEncoding": "base64"},
            "format": {"type": "string", "description": "png or jpeg"},
        },
    })
}

/// `foxglove.RawImage`.
pub fn raw_image() -> Value {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "foxglove.RawImage",
        "type": "object",
        "properties": {
            "timestamp": time(),
            "frame_id": {"type": "string"},
            "width": {"type": "integer", "minimum": 0},
            "height": {"type": "integer", "minimum": 0},
            "encoding": {"type": "string", "description": "e.g. mono8"},
            "step": {"type": "integer", "minimum": 0},
            "data": {"type": "string", "contentEncoding": "base64"},
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use socioform_wire::*;

    fn fields_match(g: Group, encoded: Vec<u8>) {
        let v: Value = serde_json::from_slice(&encoded).expect("json");
        let mut have: Vec<String> = v.as_object().expect("object").keys().cloned().collect();
        let s = of_group(g);
        let mut want: Vec<String> = s["properties"]
            .as_object()
            .expect("properties")
            .keys()
            .cloned()
            .collect();
        have.sort();
        want.sort();
        assert_eq!(have, want, "{g:?}");
    }

    #[test]
    fn each_schema_names_exactly_the_fields_of_its_message() {
        fields_match(
            Group::RobotPose,
            encode(&RobotPose {
                schema: SCHEMA,
                stamp: 1.0,
                id: 1,
                x: 0.0,
                y: 0.0,
                theta: 0.0,
                vx: 0.0,
                vy: 0.0,
                quality: 1.0,
            }),
        );
        fields_match(
            Group::ObstaclePose,
            encode(&ObstaclePose {
                schema: SCHEMA,
                stamp: 1.0,
                id: 1,
                x: 0.0,
                y: 0.0,
                radius: 0.1,
            }),
        );
        fields_match(
            Group::VcState,
            encode(&VcState {
                schema: SCHEMA,
                stamp: 1.0,
                group: "g".into(),
                x: 0.0,
                y: 0.0,
                heading: 0.0,
                vx: 0.0,
                vy: 0.0,
                yaw_rate: 0.0,
                finished: false,
            }),
        );
        fields_match(
            Group::Reference,
            encode(&Reference {
                schema: SCHEMA,
                stamp: 1.0,
                group: "g".into(),
                id: 1,
                x: 0.0,
                y: 0.0,
                vx: 0.0,
                vy: 0.0,
            }),
        );
        fields_match(
            Group::RobotState,
            encode(&RobotState {
                schema: SCHEMA,
                stamp: 1.0,
                id: 1,
                x: 0.0,
                y: 0.0,
                theta: 0.0,
                ex: 0.0,
                ey: 0.0,
                vx: 0.0,
                vy: 0.0,
                ix: 0.0,
                iy: 0.0,
                mode: "tracking".into(),
                neighbours_heard: vec![2],
                dropped: 0,
            }),
        );
        fields_match(
            Group::StepCmd,
            encode(&StepCmd {
                schema: SCHEMA,
                stamp: 1.0,
                id: 1,
                step_x: 0.0,
                step_y: 0.0,
                step_theta: 0.0,
                period: 0.5,
                answers: 1.0,
            }),
        );
        fields_match(
            Group::Truth,
            encode(&Truth {
                schema: SCHEMA,
                stamp: 1.0,
                id: 1,
                x: 0.0,
                y: 0.0,
                theta: 0.0,
                vx: 0.0,
                vy: 0.0,
            }),
        );
        fields_match(
            Group::Clock,
            encode(&Clock {
                schema: SCHEMA,
                stamp: 1.0,
                time_scale: 1.0,
                running: true,
            }),
        );
    }
}
