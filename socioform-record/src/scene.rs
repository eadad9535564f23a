//! The scene channel: one `foxglove.SceneUpdate` per instant, so Foxglove's 3D
//! panel shows the lab with no set-up: robot bodies (cylinders, with a heading
//! arrow and their id), their safety circles, the obstacles with their safety
//! regions, every robot's reference and each group's virtual center.
//!
//! All entities are in frame `world` (metres, z up, the floor at z = 0) and live
//! until the next update replaces them by id.
//!
//! The message is serialized from typed structs in the field order of Foxglove's
//! schema, not built as a `serde_json::Value` first: with a hundred robots (their
//! safety rings 48 points each) the tree's allocations were most of sim-world's
//! time at every instant it recorded.

use serde::{Serialize, Serializer};
use serde_json::{json, Value};

/// A robot as the scene shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneRobot {
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// An obstacle as the scene shows it.
#[derive(Debug, Clone, PartialEq)]
pub enum SceneObstacle {
    Circle {
        id: u32,
        x: f64,
        y: f64,
        radius: f64,
    },
    Wall {
        id: u32,
        a: (f64, f64),
        b: (f64, f64),
    },
}

/// A group's virtual center.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneCenter {
    pub group: String,
    pub x: f64,
    pub y: f64,
    pub heading: f64,
}

/// One instant of the lab.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scene {
    /// Seconds (the recording's time base).
    pub stamp: f64,
    /// Body radius R (m).
    pub body_radius: f64,
    /// Radius of the circle drawn around each body (m).
    pub safety_radius: f64,
    /// Obstacle safety distance from the surface (m).
    pub obstacle_safe_distance: f64,
    pub robots: Vec<SceneRobot>,
    pub obstacles: Vec<SceneObstacle>,
    /// (robot id, x, y) of each reference r_i^d.
    pub references: Vec<(u32, f64, f64)>,
    pub centers: Vec<SceneCenter>,
}

/// Body height drawn (m): a NAO's.
const BODY_H: f64 = 0.57;
const OBSTACLE_H: f64 = 0.5;

/// `{sec, nsec}` of a stamp in seconds (negative or non-finite stamps give 0).
pub fn time(stamp: f64) -> Value {
    let t = Time::of(stamp);
    json!({"sec": t.sec, "nsec": t.nsec})
}

/// An empty list of what socioform does not draw (`colors`, `cubes`, …).
struct Empty;

impl Serialize for Empty {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        s.serialize_seq(Some(0))?.end()
    }
}

#[derive(Serialize)]
struct Time {
    sec: u64,
    nsec: u64,
}

impl Time {
    fn of(stamp: f64) -> Time {
        let ns = crate::stamp_ns(stamp);
        Time {
            sec: ns / 1_000_000_000,
            nsec: ns % 1_000_000_000,
        }
    }
}

#[derive(Serialize, Clone, Copy)]
struct Vec3 {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Serialize)]
struct Quaternion {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize)]
struct Pose {
    position: Vec3,
    orientation: Quaternion,
}

#[derive(Serialize, Clone, Copy)]
struct Color {
    r: f64,
    g: f64,
    b: f64,
    a: f64,
}

#[derive(Serialize)]
struct Cylinder {
    pose: Pose,
    size: Vec3,
    bottom_scale: f64,
    top_scale: f64,
    color: Color,
}

#[derive(Serialize)]
struct Arrow {
    pose: Pose,
    shaft_length: f64,
    shaft_diameter: f64,
    head_length: f64,
    head_diameter: f64,
    color: Color,
}

#[derive(Serialize)]
struct Line {
    /// 0 a strip, 1 a loop.
    #[serde(rename = "type")]
    kind: u8,
    pose: Pose,
    thickness: f64,
    scale_invariant: bool,
    points: Vec<Vec3>,
    color: Color,
    colors: Empty,
    indices: Empty,
}

#[derive(Serialize)]
struct Text {
    pose: Pose,
    billboard: bool,
    font_size: f64,
    scale_invariant: bool,
    color: Color,
    text: String,
}

#[derive(Serialize)]
struct Entity {
    timestamp: Time,
    frame_id: &'static str,
    id: String,
    lifetime: Time,
    frame_locked: bool,
    metadata: Empty,
    arrows: Vec<Arrow>,
    cubes: Empty,
    spheres: Empty,
    cylinders: Vec<Cylinder>,
    lines: Vec<Line>,
    triangles: Empty,
    texts: Vec<Text>,
    models: Empty,
}

impl Entity {
    fn new(id: String, stamp: f64) -> Entity {
        Entity {
            timestamp: Time::of(stamp),
            frame_id: "world",
            id,
            lifetime: Time { sec: 0, nsec: 0 },
            frame_locked: false,
            metadata: Empty,
            arrows: Vec::new(),
            cubes: Empty,
            spheres: Empty,
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: Empty,
            texts: Vec::new(),
            models: Empty,
        }
    }
}

#[derive(Serialize)]
struct SceneUpdate {
    deletions: Empty,
    entities: Vec<Entity>,
}

fn at(x: f64, y: f64, z: f64, theta: f64) -> Pose {
    Pose {
        position: Vec3 { x, y, z },
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: (theta / 2.0).sin(),
            w: (theta / 2.0).cos(),
        },
    }
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// The robots' colours: the same palette as the plots (matplotlib's tab10
/// without grey).
const PALETTE: [(u8, u8, u8); 9] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (188, 189, 34),
    (23, 190, 207),
];

fn robot_color(i: usize, a: f64) -> Color {
    let (r, g, b) = PALETTE[i % PALETTE.len()];
    rgba(
        f64::from(r) / 255.0,
        f64::from(g) / 255.0,
        f64::from(b) / 255.0,
        a,
    )
}

/// A circle of radius `r` around the origin of its line's pose, `n` points on
/// the floor. The points are the same for every thing of that radius at every
/// instant, and the line's pose puts the circle in place: so the recorded text
/// of a ring repeats byte for byte, which the recording's compression takes
/// almost for nothing (a hundred robots' rings are most of a scene's bytes).
fn ring(r: f64, n: usize) -> Vec<Vec3> {
    (0..n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            Vec3 {
                x: r * a.cos(),
                y: r * a.sin(),
                z: 0.01,
            }
        })
        .collect()
}

/// A closed line through `points`, placed at (x, y) on the floor.
fn loop_line(x: f64, y: f64, points: Vec<Vec3>, thickness: f64, color: Color) -> Line {
    Line {
        kind: 1,
        pose: at(x, y, 0.0, 0.0),
        thickness,
        scale_invariant: false,
        points,
        color,
        colors: Empty,
        indices: Empty,
    }
}

fn update(s: &Scene) -> SceneUpdate {
    let mut entities = Vec::with_capacity(
        s.robots.len() + s.obstacles.len() + s.references.len() + s.centers.len(),
    );
    let safety_ring = ring(s.safety_radius, 48);
    for (i, r) in s.robots.iter().enumerate() {
        let mut e = Entity::new(format!("robot/{}", r.id), s.stamp);
        e.cylinders.push(Cylinder {
            pose: at(r.x, r.y, BODY_H / 2.0, r.theta),
            size: Vec3 {
                x: 2.0 * s.body_radius,
                y: 2.0 * s.body_radius,
                z: BODY_H,
            },
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: robot_color(i, 0.85),
        });
        e.arrows.push(Arrow {
            pose: at(r.x, r.y, BODY_H + 0.02, r.theta),
            shaft_length: 0.25,
            shaft_diameter: 0.04,
            head_length: 0.1,
            head_diameter: 0.09,
            color: rgba(0.1, 0.1, 0.1, 1.0),
        });
        e.lines.push(loop_line(
            r.x,
            r.y,
            safety_ring.clone(),
            0.015,
            robot_color(i, 0.6),
        ));
        e.texts.push(Text {
            pose: at(r.x, r.y, BODY_H + 0.25, 0.0),
            billboard: true,
            font_size: 14.0,
            scale_invariant: true,
            color: rgba(0.0, 0.0, 0.0, 1.0),
            text: format!("R{}", r.id),
        });
        entities.push(e);
    }
    for o in &s.obstacles {
        match *o {
            SceneObstacle::Circle { id, x, y, radius } => {
                let mut e = Entity::new(format!("obstacle/{id}"), s.stamp);
                e.cylinders.push(Cylinder {
                    pose: at(x, y, OBSTACLE_H / 2.0, 0.0),
                    size: Vec3 {
                        x: 2.0 * radius,
                        y: 2.0 * radius,
                        z: OBSTACLE_H,
                    },
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: rgba(0.45, 0.45, 0.45, 1.0),
                });
                e.lines.push(loop_line(
                    x,
                    y,
                    ring(radius + s.obstacle_safe_distance, 64),
                    0.01,
                    rgba(0.3, 0.3, 0.3, 0.7),
                ));
                entities.push(e);
            }
            SceneObstacle::Wall { id, a, b } => {
                let mut e = Entity::new(format!("obstacle/{id}"), s.stamp);
                e.lines.push(Line {
                    kind: 0,
                    pose: at(0.0, 0.0, 0.0, 0.0),
                    thickness: 0.05,
                    scale_invariant: false,
                    points: vec![
                        Vec3 {
                            x: a.0,
                            y: a.1,
                            z: 0.05,
                        },
                        Vec3 {
                            x: b.0,
                            y: b.1,
                            z: 0.05,
                        },
                    ],
                    color: rgba(0.2, 0.2, 0.2, 1.0),
                    colors: Empty,
                    indices: Empty,
                });
                entities.push(e);
            }
        }
    }
    for (i, &(id, x, y)) in s.references.iter().enumerate() {
        let k = s.robots.iter().position(|r| r.id == id).unwrap_or(i);
        let mut e = Entity::new(format!("reference/{id}"), s.stamp);
        e.cylinders.push(Cylinder {
            pose: at(x, y, 0.005, 0.0),
            size: Vec3 {
                x: 0.08,
                y: 0.08,
                z: 0.01,
            },
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: robot_color(k, 0.9),
        });
        entities.push(e);
    }
    for c in &s.centers {
        let mut e = Entity::new(format!("center/{}", c.group), s.stamp);
        e.arrows.push(Arrow {
            pose: at(c.x, c.y, 0.02, c.heading),
            shaft_length: 0.3,
            shaft_diameter: 0.03,
            head_length: 0.12,
            head_diameter: 0.08,
            color: rgba(0.85, 0.1, 0.1, 1.0),
        });
        e.texts.push(Text {
            pose: at(c.x, c.y, 0.2, 0.0),
            billboard: true,
            font_size: 12.0,
            scale_invariant: true,
            color: rgba(0.6, 0.0, 0.0, 1.0),
            text: format!("VC {}", c.group),
        });
        entities.push(e);
    }
    SceneUpdate {
        deletions: Empty,
        entities,
    }
}

/// The `foxglove.SceneUpdate` message of one instant, as the JSON text recorded.
pub fn scene_update_json(s: &Scene) -> String {
    serde_json::to_string(&update(s)).expect("a scene serializes: every map key is a string")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The recorded text, read back.
    fn scene_update(s: &Scene) -> Value {
        serde_json::from_str(&scene_update_json(s)).expect("the scene is JSON")
    }

    /// The scene as it was first written, one `json!` tree per part: the typed
    /// message must be the same JSON.
    mod reference {
        use super::super::{Scene, SceneObstacle, BODY_H, OBSTACLE_H, PALETTE};
        use serde_json::{json, Value};

        fn time(stamp: f64) -> Value {
            let ns = crate::stamp_ns(stamp);
            json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
        }

        fn yaw(theta: f64) -> Value {
            json!({"x": 0.0, "y": 0.0, "z": (theta / 2.0).sin(), "w": (theta / 2.0).cos()})
        }
        fn at(x: f64, y: f64, z: f64, theta: f64) -> Value {
            json!({"position": {"x": x, "y": y, "z": z}, "orientation": yaw(theta)})
        }
        fn rgba(r: f64, g: f64, b: f64, a: f64) -> Value {
            json!({"r": r, "g": g, "b": b, "a": a})
        }
        fn robot_color(i: usize, a: f64) -> Value {
            let (r, g, b) = PALETTE[i % PALETTE.len()];
            rgba(
                f64::from(r) / 255.0,
                f64::from(g) / 255.0,
                f64::from(b) / 255.0,
                a,
            )
        }

        fn entity(id: String, stamp: f64, parts: Value) -> Value {
            let mut e = json!({
                "timestamp": time(stamp),
                "frame_id": "world",
                "id": id,
                "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": false,
                "metadata": [],
                "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
                "lines": [], "triangles": [], "texts": [], "models": [],
            });
            if let (Some(e), Some(p)) = (e.as_object_mut(), parts.as_object()) {
                for (k, v) in p {
                    e.insert(k.clone(), v.clone());
                }
            }
            e
        }

        fn ring(r: f64, n: usize) -> Value {
            let pts: Vec<Value> = (0..n)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / n as f64;
                    json!({"x": r * a.cos(), "y": r * a.sin(), "z": 0.01})
                })
                .collect();
            Value::Array(pts)
        }

        fn loop_line(x: f64, y: f64, points: Value, thickness: f64, color: Value) -> Value {
            json!({"type": 1, "pose": at(x, y, 0.0, 0.0), "thickness": thickness,
                "scale_invariant": false, "points": points, "color": color, "colors": [], "indices": []})
        }

        /// The `foxglove.SceneUpdate` message of one instant.
        pub fn scene_update(s: &Scene) -> Value {
            let mut entities = Vec::new();
            for (i, r) in s.robots.iter().enumerate() {
                entities.push(entity(
                    format!("robot/{}", r.id),
                    s.stamp,
                    json!({
                        "cylinders": [{
                            "pose": at(r.x, r.y, BODY_H / 2.0, r.theta),
                            "size": {"x": 2.0 * s.body_radius, "y": 2.0 * s.body_radius, "z": BODY_H},
                            "bottom_scale": 1.0, "top_scale": 1.0, "color": robot_color(i, 0.85)}],
                        "arrows": [{
                            "pose": at(r.x, r.y, BODY_H + 0.02, r.theta),
                            "shaft_length": 0.25, "shaft_diameter": 0.04,
                            "head_length": 0.1, "head_diameter": 0.09, "color": rgba(0.1, 0.1, 0.1, 1.0)}],
                        "lines": [loop_line(r.x, r.y, ring(s.safety_radius, 48), 0.015, robot_color(i, 0.6))],
                        "texts": [{
                            "pose": at(r.x, r.y, BODY_H + 0.25, 0.0), "billboard": true,
                            "font_size": 14.0, "scale_invariant": true,
                            "color": rgba(0.0, 0.0, 0.0, 1.0), "text": format!("R{}", r.id)}],
                    }),
                ));
            }
            for o in &s.obstacles {
                match *o {
                    SceneObstacle::Circle { id, x, y, radius } => entities.push(entity(
                        format!("obstacle/{id}"),
                        s.stamp,
                        json!({
                            "cylinders": [{
                                "pose": at(x, y, OBSTACLE_H / 2.0, 0.0),
                                "size": {"x": 2.0 * radius, "y": 2.0 * radius, "z": OBSTACLE_H},
                                "bottom_scale": 1.0, "top_scale": 1.0, "color": rgba(0.45, 0.45, 0.45, 1.0)}],
                            "lines": [loop_line(x, y, ring(radius + s.obstacle_safe_distance, 64),
                                0.01, rgba(0.3, 0.3, 0.3, 0.7))],
                        }),
                    )),
                    SceneObstacle::Wall { id, a, b } => entities.push(entity(
                        format!("obstacle/{id}"),
                        s.stamp,
                        json!({"lines": [{
                            "type": 0, "pose": at(0.0, 0.0, 0.0, 0.0), "thickness": 0.05,
                            "scale_invariant": false,
                            "points": [{"x": a.0, "y": a.1, "z": 0.05}, {"x": b.0, "y": b.1, "z": 0.05}],
                            "color": rgba(0.2, 0.2, 0.2, 1.0), "colors": [], "indices": []}]}),
                    )),
                }
            }
            for (i, &(id, x, y)) in s.references.iter().enumerate() {
                let k = s.robots.iter().position(|r| r.id == id).unwrap_or(i);
                entities.push(entity(
                    format!("reference/{id}"),
                    s.stamp,
                    json!({"cylinders": [{
                        "pose": at(x, y, 0.005, 0.0),
                        "size": {"x": 0.08, "y": 0.08, "z": 0.01},
                        "bottom_scale": 1.0, "top_scale": 1.0, "color": robot_color(k, 0.9)}]}),
                ));
            }
            for c in &s.centers {
                entities.push(entity(
                    format!("center/{}", c.group),
                    s.stamp,
                    json!({
                        "arrows": [{
                            "pose": at(c.x, c.y, 0.02, c.heading),
                            "shaft_length": 0.3, "shaft_diameter": 0.03,
                            "head_length": 0.12, "head_diameter": 0.08, "color": rgba(0.85, 0.1, 0.1, 1.0)}],
                        "texts": [{
                            "pose": at(c.x, c.y, 0.2, 0.0), "billboard": true, "font_size": 12.0,
                            "scale_invariant": true, "color": rgba(0.6, 0.0, 0.0, 1.0),
                            "text": format!("VC {}", c.group)}],
                    }),
                ));
            }
            json!({"deletions": [], "entities": entities})
        }
    }

    #[test]
    fn the_typed_message_is_the_json_of_the_reference() {
        let s = Scene {
            stamp: 12.345678,
            body_radius: 0.2,
            safety_radius: 0.35,
            obstacle_safe_distance: 0.6,
            robots: (1..=11)
                .map(|id| SceneRobot {
                    id,
                    x: 0.3 * f64::from(id),
                    y: -1.7 + 0.11 * f64::from(id),
                    theta: 0.37 * f64::from(id) - 2.0,
                })
                .collect(),
            obstacles: vec![
                SceneObstacle::Circle {
                    id: 0,
                    x: 2.0,
                    y: 0.6,
                    radius: 0.1,
                },
                SceneObstacle::Wall {
                    id: 1,
                    a: (0.0, -3.0),
                    b: (10.0, -3.0),
                },
            ],
            references: (1..=11)
                .rev()
                .map(|id| (id, 0.3 * f64::from(id) + 0.05, -1.6))
                .chain([(99, 1.0, 1.0)])
                .collect(),
            centers: vec![
                SceneCenter {
                    group: "east-1".into(),
                    x: 1.5,
                    y: -1.0,
                    heading: 0.2,
                },
                SceneCenter {
                    group: "west".into(),
                    x: -1.5,
                    y: 1.0,
                    heading: 3.0,
                },
            ],
        };
        assert_eq!(scene_update(&s), reference::scene_update(&s));
        // An empty scene too.
        assert_eq!(
            scene_update(&Scene::default()),
            reference::scene_update(&Scene::default())
        );
    }

    #[test]
    fn the_scene_has_one_entity_per_thing_shown() {
        let s = Scene {
            stamp: 1.25,
            body_radius: 0.2,
            safety_radius: 0.35,
            obstacle_safe_distance: 0.6,
            robots: vec![SceneRobot {
                id: 1,
                x: 1.0,
                y: 2.0,
                theta: 0.5,
            }],
            obstacles: vec![
                SceneObstacle::Circle {
                    id: 0,
                    x: 2.0,
                    y: 0.6,
                    radius: 0.1,
                },
                SceneObstacle::Wall {
                    id: 1,
                    a: (0.0, 0.0),
                    b: (1.0, 0.0),
                },
            ],
            references: vec![(1, 1.1, 2.0)],
            centers: vec![SceneCenter {
                group: "g".into(),
                x: 0.0,
                y: 0.0,
                heading: 0.0,
            }],
        };
        let v = scene_update(&s);
        let e = v["entities"].as_array().expect("entities");
        let ids: Vec<&str> = e.iter().filter_map(|e| e["id"].as_str()).collect();
        assert_eq!(
            ids,
            [
                "robot/1",
                "obstacle/0",
                "obstacle/1",
                "reference/1",
                "center/g"
            ]
        );
        assert_eq!(e[0]["timestamp"]["sec"], 1);
        assert_eq!(e[0]["timestamp"]["nsec"], 250_000_000);
        assert_eq!(e[0]["cylinders"][0]["size"]["x"], 0.4);
        let w = e[0]["cylinders"][0]["pose"]["orientation"]["w"]
            .as_f64()
            .expect("w");
        assert!((w - (0.25f64).cos()).abs() < 1e-12);
        // Each ring, its points taken through its line's pose, is the safety
        // circle around its robot or obstacle.
        for (entity, (cx, cy), r, n) in
            [(&e[0], (1.0, 2.0), 0.35, 48), (&e[1], (2.0, 0.6), 0.7, 64)]
        {
            let line = &entity["lines"][0];
            assert_eq!(line["type"], 1);
            let (px, py) = (
                line["pose"]["position"]["x"].as_f64().expect("x"),
                line["pose"]["position"]["y"].as_f64().expect("y"),
            );
            assert_eq!(line["pose"]["orientation"]["w"], 1.0);
            let points = line["points"].as_array().expect("points");
            assert_eq!(points.len(), n);
            for q in points {
                let (x, y) = (
                    px + q["x"].as_f64().expect("x"),
                    py + q["y"].as_f64().expect("y"),
                );
                assert!(((x - cx).hypot(y - cy) - r).abs() < 1e-12, "{x} {y}");
            }
        }
    }

    #[test]
    fn every_robot_ring_is_the_same_text() {
        let s = Scene {
            stamp: 3.0,
            body_radius: 0.2,
            safety_radius: 0.35,
            robots: vec![
                SceneRobot {
                    id: 1,
                    x: 1.0,
                    y: 2.0,
                    theta: 0.5,
                },
                SceneRobot {
                    id: 2,
                    x: -7.25,
                    y: 0.125,
                    theta: -2.0,
                },
            ],
            ..Scene::default()
        };
        let v = scene_update(&s);
        let points = |k: usize| v["entities"][k]["lines"][0]["points"].to_string();
        assert_eq!(points(0), points(1));
        assert_ne!(
            v["entities"][0]["lines"][0]["pose"],
            v["entities"][1]["lines"][0]["pose"]
        );
    }
}
