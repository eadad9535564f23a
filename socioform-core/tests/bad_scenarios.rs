//! Bad scenario files: each case is the valid base scenario below with one thing
//! broken, and each must be refused with a message that names the file, the key
//! and what is allowed.

use socioform_core::error::ConfigError;
use socioform_core::scenario::Scenario;

const ORIGIN: &str = "bad.toml";

/// A small valid scenario, after `deploy/scenarios/paper-fig10.toml`: a triangle
/// of three robots, a lone fourth robot, an obstacle, a wall, explicit topology.
const BASE: &str = r#"name = "base"
description = "a triangle, a lone robot, an obstacle and a wall"
duration = 60.0
dt = 0.1
preset = "paper"

[params]
alpha = 0.5
obstacle_strength = 1.0

[[robots]]
id = 1
start = [0.73, 1.19]

[[robots]]
id = 2
start = [0.0, 1.22]

[[robots]]
id = 3
start = [0.0, 0.43]

[[robots]]
id = 4
start = [7.18, 0.44]

[[obstacles]]
id = 1
center = [2.0, 0.6]
radius = 0.15

[[walls]]
from = [-1.0, -1.0]
to = [8.0, -1.0]

[[groups]]
name = "formation"
members = [1, 2, 3]
speed = 0.1
travel = [[6.0, 0.0]]

[[groups]]
name = "r4"
members = [4]
speed = 0.1
waypoints = [[0.0, 0.6]]

[topology]
ids = [1, 2, 3, 4]
adjacency = [
  [0, 1, 1, 0],
  [1, 0, 1, 0],
  [1, 1, 0, 0],
  [0, 0, 0, 0],
]
"#;

/// The base with `from` (which must occur exactly once) replaced by `to`.
fn with(from: &str, to: &str) -> String {
    assert_eq!(
        BASE.matches(from).count(),
        1,
        "the test's own edit: `{from}` must occur once in the base"
    );
    BASE.replacen(from, to, 1)
}

/// Parses `text` as bad.toml, expects an error and returns its Display.
fn refused(text: &str) -> String {
    let result: Result<Scenario, ConfigError> = Scenario::from_toml_str(text, ORIGIN);
    match result {
        Ok(_) => panic!("a bad scenario was accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

/// The message starts with the file name, contains each of `parts`, and is one
/// line (it is printed as one line of a command-line tool's error).
fn assert_says(msg: &str, parts: &[&str]) {
    assert!(
        msg.starts_with(&format!("{ORIGIN}: ")),
        "the message should start with the file name: {msg:?}"
    );
    for part in parts {
        assert!(msg.contains(part), "expected {part:?} in {msg:?}");
    }
    assert!(
        !msg.contains('\n'),
        "the message should be one line, without a line break: {msg:?}"
    );
}

#[test]
fn the_base_scenario_is_valid() {
    let s = Scenario::from_toml_str(BASE, ORIGIN).expect("the base scenario parses");
    assert_eq!(s.robots.len(), 4);
    assert_eq!(s.groups.len(), 2);
    assert_eq!(s.obstacles.len(), 2);
    assert_eq!(s.params.alpha, 0.5);
    // R1–R3 hear each other; R4 hears no one.
    assert_eq!(s.neighbours[0].len(), 2);
    assert!(s.neighbours[3].is_empty());
}

// ------------------------------------------------------------- missing keys

#[test]
fn a_missing_duration_is_named() {
    let msg = refused(&with("duration = 60.0\n", ""));
    assert_says(&msg, &["missing", "`duration`"]);
}

#[test]
fn a_group_without_speed_names_the_group_and_the_key() {
    let msg = refused(&with(
        "members = [1, 2, 3]\nspeed = 0.1\n",
        "members = [1, 2, 3]\n",
    ));
    assert_says(&msg, &["groups[0]", "missing", "`speed`"]);
}

// ------------------------------------------------------------- wrong types

#[test]
fn a_speed_given_as_text_names_the_key_and_the_type_expected() {
    let msg = refused(&with(
        "members = [1, 2, 3]\nspeed = 0.1\n",
        "members = [1, 2, 3]\nspeed = \"fast\"\n",
    ));
    assert_says(&msg, &["groups[0].speed", "\"fast\"", "expected a number"]);
}

#[test]
fn a_start_with_text_in_it_names_the_coordinate_and_the_type_expected() {
    let msg = refused(&with("start = [0.73, 1.19]", "start = [1, \"a\"]"));
    assert_says(&msg, &["robots[0].start[1]", "\"a\"", "expected a number"]);
}

#[test]
fn a_parameter_given_as_text_names_the_parameter_and_the_type_expected() {
    let msg = refused(&with("alpha = 0.5", "alpha = \"high\""));
    assert_says(&msg, &["params.alpha", "\"high\"", "expected a number"]);
}

#[test]
fn a_negative_or_fractional_robot_id_says_which_ids_are_allowed_in_words() {
    for bad in ["id = -1", "id = 1.5"] {
        let msg = refused(&BASE.replacen("id = 1", bad, 1));
        assert_says(
            &msg,
            &[
                "robots[0].id",
                "expected a whole number from 0 to 4294967295",
            ],
        );
        assert!(!msg.contains("u32"), "a Rust type name in {msg:?}");
    }
}

// ------------------------------------------------------------- adjacency shape

#[test]
fn an_adjacency_with_three_rows_for_four_ids_is_not_square() {
    let msg = refused(&with("  [0, 0, 0, 0],\n", ""));
    assert_says(
        &msg,
        &[
            "topology.adjacency",
            "3 rows for 4 robots",
            "square 4×4 matrix",
        ],
    );
}

#[test]
fn an_adjacency_row_with_three_entries_names_the_row() {
    let msg = refused(&with("  [1, 0, 1, 0],\n", "  [1, 0, 1],\n"));
    assert_says(&msg, &["topology.adjacency[1]", "3 entries", "expected 4"]);
}

// ------------------------------------------------------------- unknown ids

#[test]
fn an_unknown_robot_in_a_group_names_the_member_and_the_known_ids() {
    let msg = refused(&with("members = [1, 2, 3]", "members = [1, 9, 3]"));
    assert_says(
        &msg,
        &[
            "groups[0].members[1]",
            "unknown robot id 9",
            "known ids: 1, 2, 3, 4",
        ],
    );
}

#[test]
fn an_unknown_robot_in_the_topology_names_the_entry_and_the_known_ids() {
    let msg = refused(&with("ids = [1, 2, 3, 4]", "ids = [1, 2, 7, 4]"));
    assert_says(
        &msg,
        &[
            "topology.ids[2]",
            "unknown robot id 7",
            "known ids: 1, 2, 3, 4",
        ],
    );
}

// ------------------------------------------------------------- out of range

#[test]
fn a_negative_alpha_names_the_parameter_and_its_range() {
    let msg = refused(&with("alpha = 0.5", "alpha = -1.0"));
    assert_says(&msg, &["params.alpha", "-1", "a number in (0, 20]"]);
}

#[test]
fn a_negative_integer_obstacle_strength_names_the_parameter_and_its_range() {
    let msg = refused(&with("obstacle_strength = 1.0", "obstacle_strength = -2"));
    assert_says(
        &msg,
        &["params.obstacle_strength", "-2", "a number in [0, 100]"],
    );
}

// ------------------------------------------------------------- NaN

#[test]
fn a_nan_start_names_the_coordinate_and_asks_for_a_finite_number() {
    let msg = refused(&with("start = [0.73, 1.19]", "start = [nan, 0.0]"));
    assert_says(&msg, &["robots[0].start[0]", "NaN", "finite"]);
}

#[test]
fn a_nan_alpha_names_the_parameter_and_its_range() {
    let msg = refused(&with("alpha = 0.5", "alpha = nan"));
    assert_says(&msg, &["params.alpha", "NaN", "a number in (0, 20]"]);
}

#[test]
fn a_nan_radius_names_the_obstacle_and_asks_for_a_finite_radius() {
    let msg = refused(&with("radius = 0.15", "radius = nan"));
    assert_says(&msg, &["obstacles[0].radius", "NaN", "finite"]);
}

// ------------------------------------------------------------- unknown names

#[test]
fn an_unknown_parameter_is_named_with_the_known_ones() {
    let msg = refused(&with("alpha = 0.5", "alpah = 0.5"));
    assert_says(
        &msg,
        &[
            "params.alpah",
            "unknown parameter",
            "expected one of",
            "alpha",
            "obstacle_strength",
        ],
    );
}

#[test]
fn an_unknown_preset_is_named_with_the_known_ones() {
    let msg = refused(&with("preset = \"paper\"", "preset = \"papr\""));
    assert_says(
        &msg,
        &["preset", "\"papr\"", "expected one of paper, helbing1995"],
    );
}

#[test]
fn an_unknown_top_level_key_is_named_with_the_known_ones() {
    let msg = refused(&with("dt = 0.1\n", "dt = 0.1\ncolour = \"red\"\n"));
    assert_says(
        &msg,
        &["unknown field `colour`", "expected one of", "`duration`"],
    );
}

// ------------------------------------------------------------- syntax

#[test]
fn a_toml_syntax_error_names_its_line() {
    // Line 4 of the base is `dt = 0.1`.
    assert_eq!(BASE.lines().nth(3), Some("dt = 0.1"));
    let msg = refused(&with("dt = 0.1\n", "dt = = 0.1\n"));
    assert_says(&msg, &["line 4"]);
}

// ------------------------------------------------------------- consistency

#[test]
fn a_duplicate_robot_id_names_the_second_robot() {
    let msg = refused(&with("id = 2\nstart", "id = 1\nstart"));
    assert_says(
        &msg,
        &["robots[1].id", "robot id 1 appears twice", "must be unique"],
    );
}

#[test]
fn a_robot_in_no_group_is_named() {
    let msg = refused(&with(
        "[[groups]]\nname = \"r4\"\nmembers = [4]\nspeed = 0.1\nwaypoints = [[0.0, 0.6]]\n",
        "",
    ));
    assert_says(
        &msg,
        &["robots[3]", "robot 4 belongs to no group", "group of one"],
    );
}

// ------------------------------------------------------------- the camera

/// The base with a `[camera]` section of these keys.
fn with_camera(keys: &str) -> String {
    format!("{BASE}\n[camera]\n{keys}\n")
}

#[test]
fn a_distortion_is_judged_over_the_image_it_covers() {
    // A square 90° image: its corners lie at r = √2 in the normalized image,
    // where k1 = −0.05 keeps the lens monotonic (1 + 3·k1·r² = 0.7).
    let square = with_camera("width = 1200\nheight = 1200\nheight_m = 7.0");
    Scenario::from_toml_str(&square, ORIGIN).expect("a mild barrel over a square image");
    // k1 = −0.2 folds it over before the corners (1 + 3·k1·r² = −0.2).
    let msg = refused(&with_camera("width = 1200\nheight = 1200\nk1 = -0.2"));
    assert_says(&msg, &["camera.k1", "folds the image over"]);
    // An off-centre principal point moves the farthest corner out: cx = 0 puts
    // it at r = √5, where k1 = −0.1 folds (1 + 3·k1·r² = −0.5) although it would
    // not with the centre in the middle (r = √2: 0.4).
    Scenario::from_toml_str(
        &with_camera("width = 1200\nheight = 1200\nk1 = -0.1"),
        ORIGIN,
    )
    .expect("centred");
    let msg = refused(&with_camera(
        "width = 1200\nheight = 1200\nk1 = -0.1\ncx = 0.0",
    ));
    assert_says(&msg, &["camera.k1"]);
}

#[test]
fn two_robots_starting_body_to_body_are_refused() {
    let msg = refused(&with("start = [0.0, 1.22]", "start = [0.5, 1.19]"));
    assert_says(
        &msg,
        &[
            "bad.toml",
            "robots[1].start",
            "robot 2 starts 0.230 m from robot 1 (centres), closer than two bodies (0.40 m)",
            "collide at t = 0",
        ],
    );
    // Touching is allowed: 0.40 m apart, centre to centre.
    Scenario::from_toml_str(&with("start = [0.0, 1.22]", "start = [0.33, 1.19]"), ORIGIN)
        .expect("bodies touching at the start");
}

#[test]
fn a_robot_starting_in_an_obstacle_or_against_a_wall_is_refused() {
    let msg = refused(&with("start = [7.18, 0.44]", "start = [2.1, 0.6]"));
    assert_says(
        &msg,
        &[
            "robots[3].start",
            "robot 4 starts -0.050 m from obstacle 1's surface, closer than its body's radius (0.20 m)",
        ],
    );
    let msg = refused(&with("start = [7.18, 0.44]", "start = [7.18, -0.9]"));
    assert_says(
        &msg,
        &[
            "robots[3].start",
            "robot 4 starts 0.100 m from wall",
            "(0.20 m)",
        ],
    );
}

#[test]
fn a_huge_number_is_shown_in_exponent_form_not_in_all_its_digits() {
    let msg = refused(&with(
        "id = 4\nstart = [7.18, 0.44]",
        "id = 4\nstart = [7.18, 0.44]\nheading_deg = 1e300",
    ));
    assert_says(
        &msg,
        &[
            "robots[3].heading_deg",
            "= 1e300:",
            "an angle in [-360, 360] degrees",
        ],
    );
    assert!(msg.len() < 120, "{msg}");
    let msg = refused(&with("alpha = 0.5", "alpha = -1e200"));
    assert_says(&msg, &["params.alpha", "= -1e200:"]);
    let msg = refused(&with("start = [0.73, 1.19]", "start = [1e30, 1.19]"));
    assert_says(&msg, &["robots[0].start", "[1e30, 1.19]"]);
}

// ------------------------------------------------------------- goals

#[test]
fn goals_closer_than_two_bodies_are_refused() {
    // R4 would end 0.17 m from R3's goal, (6.0, 0.43).
    let msg = refused(&with(
        "waypoints = [[0.0, 0.6]]",
        "waypoints = [[6.0, 0.6]]",
    ));
    assert_says(
        &msg,
        &[
            "groups[1]",
            "robot 4's goal (6.00, 0.60) is 0.170 m from robot 3's goal",
            "closer than two bodies (0.40 m)",
            "cannot both reach them",
        ],
    );
    // Touching is allowed: 0.40 m apart, centre to centre.
    Scenario::from_toml_str(
        &with("waypoints = [[0.0, 0.6]]", "waypoints = [[6.0, 0.03]]"),
        ORIGIN,
    )
    .expect("goals touching");
}

#[test]
fn a_goal_in_an_obstacle_or_against_a_wall_is_refused() {
    let msg = refused(&with(
        "waypoints = [[0.0, 0.6]]",
        "waypoints = [[2.1, 0.6]]",
    ));
    assert_says(
        &msg,
        &[
            "groups[1]",
            "robot 4's goal (2.10, 0.60) is -0.050 m from obstacle 1's surface",
            "closer than its body's radius (0.20 m): it cannot reach it",
        ],
    );
    let msg = refused(&with(
        "waypoints = [[0.0, 0.6]]",
        "waypoints = [[4.0, -0.9]]",
    ));
    assert_says(&msg, &["robot 4's goal (4.00, -0.90) is 0.100 m from wall"]);
}

// ------------------------------------------------------------- walls in the way

#[test]
fn references_that_run_into_a_wall_are_named_but_the_scenario_runs() {
    let ok = Scenario::from_toml_str(BASE, ORIGIN).expect("base");
    assert!(
        ok.walls_in_the_way().is_empty(),
        "{:?}",
        ok.walls_in_the_way()
    );
    // The formation walks 3 m south as well, through the wall at y = -1: R3, the
    // lowest, reaches a body's radius of it first.
    let s = Scenario::from_toml_str(
        &with("travel = [[6.0, 0.0]]", "travel = [[6.0, -3.0]]"),
        ORIGIN,
    )
    .expect("a path through a wall is a warning, not a refusal");
    let found = s.walls_in_the_way();
    assert_eq!(found.len(), 1, "{found:?}");
    let w = &found[0];
    assert_eq!(w.group, "formation");
    assert_eq!(w.robots, vec![1, 2, 3]);
    let wall = s
        .obstacles
        .iter()
        .find(|o| o.id == w.wall)
        .expect("the wall");
    assert!(matches!(
        wall.shape,
        socioform_core::social_force::Obstacle::Wall { .. }
    ));
    // R3 starts at y = 0.43 and its reference falls 3 m over a 45^0.5 m path
    // walked at 0.1 m/s: it is a body's radius (0.2 m) above the wall, at
    // y = -0.8, after (0.43 + 0.8) × 45^0.5 / 3 / 0.1 s ≈ 27.5 s.
    assert!((w.first_s - 27.5).abs() < 0.15, "first at {} s", w.first_s);
    let line = w.to_string();
    assert!(
        line.contains("group \"formation\"") && line.contains("R1, R2, R3"),
        "{line}"
    );
}

#[test]
fn a_fast_reference_that_jumps_a_wall_between_two_instants_is_named_and_one_after_the_run_is_not() {
    // One robot walking +x at 5 m/s, sampled every second (5 m apart): no
    // instant of its reference is near the thin wall at x = 2.5, but the piece
    // between t = 0 and 1 s crosses it.
    let text = |duration: &str| {
        format!(
            r#"name = "fast"
duration = {duration}
dt = 1.0
sample_period = 1.0
[[robots]]
id = 1
start = [0.0, 0.0]
[[walls]]
id = 7
from = [2.5, -1.0]
to = [2.5, 1.0]
[[groups]]
name = "dash"
members = [1]
speed = 5.0
waypoints = [[20.0, 0.0]]
"#
        )
    };
    let s = Scenario::from_toml_str(&text("10.0"), ORIGIN).expect("parses");
    let found = s.walls_in_the_way();
    assert_eq!(found.len(), 1, "{found:?}");
    assert_eq!((found[0].wall, found[0].robots.clone()), (7, vec![1]));
    assert!(found[0].first_s <= 1.0 + 1e-9, "{found:?}");
    // A path beyond the wall that the run never reaches: a wall at x = 12.5 is
    // crossed at t = 2.5 s, after a 2 s run.
    let later = text("2.0")
        .replace("[2.5, -1.0]", "[12.5, -1.0]")
        .replace("[2.5, 1.0]", "[12.5, 1.0]");
    let s = Scenario::from_toml_str(&later, ORIGIN).expect("parses");
    assert!(
        s.walls_in_the_way().is_empty(),
        "{:?}",
        s.walls_in_the_way()
    );
}
