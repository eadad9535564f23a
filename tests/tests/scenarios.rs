//! The shipped scenarios, run in one process, meet their acceptance; and the bare
//! model's known failures (SPEC §2) are answered, each pinned by a scenario.

use socioform_core::Vec2;
use socioform_tests::{run, scenario, scenario_text};

fn assert_no_overlap(r: &socioform_tests::Run) {
    let o = &r.report.body_overlaps;
    assert_eq!(o.total, 0, "{}: body overlaps {o:?}", r.report.scenario);
}

#[test]
fn paper_fig10_meets_the_paper_acceptance() {
    let r = run(scenario("paper-fig10"));
    let rep = &r.report;
    let min = rep.min_robot_distance.as_ref().expect("pairs").value_m;
    assert!(min >= 0.40, "closest robot centres {min} m");
    let c = rep.min_obstacle_clearance.as_ref().expect("obstacle");
    assert!(
        c.centre_distance_m >= 0.35,
        "closest to the obstacle's centre {} m",
        c.centre_distance_m
    );
    let g = rep
        .groups
        .iter()
        .find(|g| g.name == "formation")
        .expect("formation group");
    assert!(
        g.formation_rms_final_m <= 0.05,
        "final formation RMS {}",
        g.formation_rms_final_m
    );
    let end4 = r.track(4).last().expect("samples").1.position();
    let d4 = (end4 - Vec2::new(0.0, 0.6)).norm();
    assert!(d4 <= 0.10, "R4 ends {d4} m from (0, 0.6)");
    assert!(rep.robots.iter().all(|x| x.reached), "{:?}", rep.robots);
    assert_no_overlap(&r);
}

/// SPEC §3: R2 and R3 move with R1 as the group avoids the obstacle — the
/// consensus term moves the others though nothing is in front of them.
#[test]
fn paper_fig10_group_members_move_with_the_one_that_avoids() {
    let s = scenario("paper-fig10");
    let r = run(s.clone());
    // Find the instant the member pushed hardest by the obstacle is furthest off its
    // reference, while passing the obstacle (x within 1 m of it).
    let mut best = (0.0, 0usize, 0usize);
    for (k, &(t, _)) in r.samples[0].iter().enumerate() {
        for i in 0..3 {
            let p = r.samples[i][k].1.position();
            if (p.x - 2.0).abs() > 1.0 {
                continue;
            }
            let e = (p - s.reference(i, t).position).norm();
            if e > best.0 {
                best = (e, i, k);
            }
        }
    }
    let (emax, avoider, k) = best;
    assert!(
        emax > 0.05,
        "nobody avoided the obstacle (largest error {emax})"
    );
    let t = r.samples[0][k].0;
    let ea = r.samples[avoider][k].1.position() - s.reference(avoider, t).position;
    for i in (0..3).filter(|&i| i != avoider) {
        let ei = r.samples[i][k].1.position() - s.reference(i, t).position;
        assert!(
            ei.dot(&ea) > 0.0 && ei.norm() > 0.25 * ea.norm(),
            "R{} does not move with R{} at t = {t}: {ei:?} vs {ea:?}",
            i + 1,
            avoider + 1
        );
    }
}

#[test]
fn head_on_pair_passes_without_locking() {
    let r = run(scenario("head-on"));
    assert_no_overlap(&r);
    for x in &r.report.robots {
        assert!(x.reached, "R{} did not reach its goal: {x:?}", x.id);
        // The reference arrives at 60 s; a lock would hold them far longer.
        assert!(
            x.time_to_goal_s.unwrap_or(f64::MAX) < 90.0,
            "R{} took {:?} s",
            x.id,
            x.time_to_goal_s
        );
    }
}

#[test]
fn corridor_static_walker_passes_a_standing_robot() {
    let r = run(scenario("corridor-static"));
    assert_no_overlap(&r);
    assert!(
        r.report.robots.iter().all(|x| x.reached),
        "{:?}",
        r.report.robots
    );
}

#[test]
fn crossing_formations_pass_each_other() {
    let r = run(scenario("crossing"));
    assert_no_overlap(&r);
    assert!(
        r.report.robots.iter().all(|x| x.reached),
        "{:?}",
        r.report.robots
    );
    for g in &r.report.groups {
        assert!(
            g.formation_rms_final_m <= 0.05,
            "{}: {}",
            g.name,
            g.formation_rms_final_m
        );
    }
}

/// Every shipped scenario loads, and no robot's reference runs into a wall, where
/// the robot would have to stop and miss its goal (hall-crossing-100 once sent its
/// north formations' goals past the hall's north wall).
#[test]
fn no_shipped_scenario_sends_a_reference_into_a_wall() {
    let dir = socioform_tests::workspace().join("deploy/scenarios");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("read {}: {e}", dir.display()))
        .filter_map(|e| {
            let name = e.ok()?.file_name().into_string().ok()?;
            name.strip_suffix(".toml").map(str::to_string)
        })
        .collect();
    names.sort();
    assert!(names.len() >= 6, "shipped scenarios: {names:?}");
    for name in names {
        let found = scenario(&name).walls_in_the_way();
        assert!(
            found.is_empty(),
            "{name}: {:?}",
            found.iter().map(|w| w.to_string()).collect::<Vec<_>>()
        );
    }
}

/// A hall of 100 robots: no body overlaps, and at least 95 % reach their goals.
fn assert_hall_gets_through(name: &str) {
    let r = run(scenario(name));
    assert_eq!(r.report.robots_count, 100);
    assert_no_overlap(&r);
    assert!(
        r.report.reached_fraction >= 0.95,
        "{name}: reached {}",
        r.report.reached_fraction
    );
}

#[test]
fn hall_100_no_overlap_and_95_percent_reach_their_goals() {
    assert_hall_gets_through("hall-100");
}

/// Four formations walk north through the six east/west formations of the hall:
/// every formation gets through (in the hall as it was, the north formations'
/// goals lay past the north wall, and they stood in the top lane's way).
#[test]
fn hall_crossing_100_no_overlap_and_95_percent_reach_their_goals() {
    assert_hall_gets_through("hall-crossing-100");
}

const LONE_ROBOT: &str = r#"
name = "weakness"
duration = 150.0
settle_time = 2.0
preset = "PRESET"
[[robots]]
id = 1
start = [0.0, 0.0]
[[groups]]
name = "r1"
members = [1]
speed = 0.1
waypoints = [[GOAL]]
"#;

fn lone(preset: &str, goal: &str, extra: &str) -> String {
    LONE_ROBOT.replace("PRESET", preset).replace("GOAL", goal) + extra
}

/// An obstacle exactly on the path: attraction and push balance on the line
/// through its centre (a local minimum of the bare model). The detour goes around.
#[test]
fn obstacle_dead_ahead_is_passed_not_stuck_at() {
    for preset in ["paper", "helbing1995"] {
        let text = lone(
            preset,
            "6.0, 0.0",
            "[[obstacles]]\nid = 1\ncenter = [3.0, 0.0]\nradius = 0.3\n",
        );
        let r = run(scenario_text(&text));
        assert_no_overlap(&r);
        let x = &r.report.robots[0];
        assert!(x.reached, "{preset}: stuck {x:?}");
        assert!(
            x.time_to_goal_s.unwrap_or(f64::MAX) < 90.0,
            "{preset}: {x:?}"
        );
    }
}

/// Walking along a wall inside its safety region: the robot settles at a distance
/// instead of bouncing between the wall's push and its reference.
#[test]
fn walking_along_a_wall_does_not_oscillate() {
    for preset in ["paper", "helbing1995"] {
        let text = lone(
            preset,
            "8.0, 0.0",
            "[[walls]]\nfrom = [-1.0, -0.45]\nto = [9.0, -0.45]\n",
        );
        let r = run(scenario_text(&text));
        assert_no_overlap(&r);
        let track = r.track(1);
        // Between x = 2 and x = 6 the robot walks steadily along the wall.
        let ys: Vec<f64> = track
            .iter()
            .filter(|(_, p)| p.x > 2.0 && p.x < 6.0)
            .map(|(_, p)| p.y)
            .collect();
        assert!(ys.len() > 100, "{preset}: too few samples");
        let mean = ys.iter().sum::<f64>() / ys.len() as f64;
        let sd = (ys.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / ys.len() as f64).sqrt();
        let mut turns = 0;
        for w in ys.windows(3) {
            if (w[1] - w[0]) * (w[2] - w[1]) < -1e-10 {
                turns += 1;
            }
        }
        assert!(sd < 0.01, "{preset}: lateral spread {sd} m along the wall");
        assert!(
            turns <= 4,
            "{preset}: lateral motion reverses {turns} times along the wall"
        );
    }
}

/// A reference behind a thin wall, with a strong preset and a high gain: the robot
/// is pulled hard at the wall but never steps through it.
#[test]
fn a_thin_wall_is_never_crossed_even_when_pulled_hard() {
    let text = lone(
        "helbing1995",
        "0.0, 3.0",
        "[params]\nalpha = 20.0\n[[walls]]\nfrom = [-3.0, 1.0]\nto = [3.0, 1.0]\n",
    )
    .replace("speed = 0.1", "speed = 5.0");
    let r = run(scenario_text(&text));
    let ys: Vec<f64> = r.track(1).iter().map(|(_, p)| p.y).collect();
    let max_y = ys.iter().copied().fold(f64::MIN, f64::max);
    assert!(
        max_y < 1.0 - 0.2,
        "the robot's body reached the wall: max y {max_y}"
    );
    assert_no_overlap(&r);
}

/// The robots of the paper run walk steadily: their lateral motion seldom reverses
/// by more than 2 mm between samples (a step aside that answered the other robot's
/// step aside once made R3 and R4 chatter at the control rate: 66 and 52 such
/// reversals).
#[test]
fn paper_fig10_robots_do_not_chatter_sideways() {
    let r = run(scenario("paper-fig10"));
    for robot in &r.world.robots {
        let ys: Vec<f64> = r.track(robot.id).iter().map(|(_, p)| p.y).collect();
        let reversals = ys
            .windows(3)
            .filter(|w| (w[1] - w[0]) * (w[2] - w[1]) < 0.0 && (w[1] - w[0]).abs() > 0.002)
            .count();
        println!("R{}: {reversals} lateral reversals", robot.id);
        assert!(
            reversals <= 20,
            "R{} reverses sideways {reversals} times",
            robot.id
        );
    }
}

/// The robots of the small shipped scenarios walk without turns that chatter:
/// no robot's turn rate reverses by more than 0.2 rad/s between two steps more
/// than twice in a run (the report's `turn_reversals`). Before the field of view's
/// edge was smoothed and the detours' side stopped following the heading, the
/// paper run had 59 such reversals (R3 27 of them), head-on 6 and corridor-static 14.
#[test]
fn small_scenarios_turn_steadily() {
    for name in ["paper-fig10", "head-on", "corridor-static"] {
        let r = run(scenario(name));
        let each: Vec<String> = r
            .report
            .robots
            .iter()
            .map(|x| format!("R{} {}", x.id, x.turn_reversals))
            .collect();
        println!("{name}: turn reversals {}", each.join(", "));
        for x in &r.report.robots {
            assert!(
                x.turn_reversals <= 2,
                "{name}: R{} reverses its turn {} times",
                x.id,
                x.turn_reversals
            );
        }
    }
}
