//! Consensus tracking of a reference (paper eq. 8): stage 3 of the virtual structure.

use crate::geometry::Vec2;

/// What robot i knows of one neighbour j of the communication graph: the entry
/// a_ij of the adjacency matrix and j's information state r_j − r_j^d.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeighbourError {
    pub weight: f64,
    pub error: Vec2,
}

/// u_i^ca = ṙ_i^d − α_i (r_i − r_i^d) − Σ_j a_ij [(r_i − r_i^d) − (r_j − r_j^d)].
///
/// Neighbours whose weight or error is not finite are left out of the sum, as a
/// neighbour that is not heard is.
pub fn consensus_term(
    alpha: f64,
    reference_velocity: Vec2,
    own_error: Vec2,
    neighbours: &[NeighbourError],
) -> Vec2 {
    let mut sum = Vec2::zeros();
    for n in neighbours {
        if n.weight.is_finite() && n.error.x.is_finite() && n.error.y.is_finite() {
            sum += (own_error - n.error) * n.weight;
        }
    }
    reference_velocity - own_error * alpha - sum
}

/// A neighbour's information state r_j − r_j^d at a later instant than the one its
/// last state reports: `position`, where it was seen `elapsed` seconds after that
/// state, less its reference carried forward at its plan ṙ_j^d from
/// `reference`, the r_j^d of that state.
///
/// A neighbour's state crosses the network after the decision it reports, so a robot
/// deciding on one instant's poses hears the states of the instant before; with the
/// state's error as it is, every neighbour's term in eq. 8 lags a control period
/// behind the robot's own, and the sum, weighted by every neighbour, swings (three
/// times the turn reversals of the in-process run in the 100-robot hall). The pose
/// heard of the neighbour at the robot's own instant brings its term to that instant.
pub fn error_carried(reference: Vec2, plan: Vec2, elapsed: f64, position: Vec2) -> Vec2 {
    position - (reference + plan * elapsed)
}

/// Where a neighbour is `elapsed` seconds after its last state, for
/// [`error_carried`]: the position that state reports (its own estimate) carried
/// forward at `velocity`, the velocity heard with its newest pose, then moved `gain`
/// of the way toward that pose, `heard` (as a robot's own estimate takes a pose:
/// `estimate`). With `gain` 1 it is the pose heard. A localizer's noise on that
/// pose would otherwise enter eq. 8 whole, once per neighbour (nine times in a
/// formation of ten): measured over Zenoh on hall-100 with 0.7 mm of noise, 13 910
/// turn reversals with the pose as heard against 3606 at gain 0.2.
pub fn neighbour_position(
    reported: Vec2,
    velocity: Vec2,
    elapsed: f64,
    heard: Vec2,
    gain: f64,
) -> Vec2 {
    let predicted = reported + velocity * elapsed;
    predicted + (heard - predicted) * gain
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_robot_in_formation_with_matching_neighbours_gets_its_reference_velocity() {
        let e = Vec2::new(0.1, -0.2);
        let n = [
            NeighbourError {
                weight: 1.0,
                error: e,
            },
            NeighbourError {
                weight: 0.5,
                error: e,
            },
        ];
        let u = consensus_term(0.0, Vec2::new(0.1, 0.0), e, &n);
        assert!((u - Vec2::new(0.1, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn a_neighbour_off_its_reference_pulls_me_the_same_way() {
        let n = [NeighbourError {
            weight: 1.0,
            error: Vec2::new(0.0, 0.3),
        }];
        let u = consensus_term(0.5, Vec2::zeros(), Vec2::zeros(), &n);
        assert!(u.y > 0.0 && u.x.abs() < 1e-15);
    }

    #[test]
    fn a_neighbours_error_is_carried_to_the_instant_it_was_seen_at() {
        // Its state: at (1.0, 2.0) with r^d at (0.9, 2.0), walking east at 0.1 m/s.
        // Seen 0.1 s later at (1.05, 2.0): r^d has moved on to (0.91, 2.0).
        let e = error_carried(
            Vec2::new(0.9, 2.0),
            Vec2::new(0.1, 0.0),
            0.1,
            Vec2::new(1.05, 2.0),
        );
        assert!((e - Vec2::new(0.14, 0.0)).norm() < 1e-12, "{e}");
        // Seen at the state's own instant, where the state put it: its own error.
        let same = error_carried(
            Vec2::new(0.9, 2.0),
            Vec2::new(0.1, 0.0),
            0.0,
            Vec2::new(1.0, 2.0),
        );
        assert!((same - Vec2::new(0.1, 0.0)).norm() < 1e-12, "{same}");
    }

    #[test]
    fn a_neighbours_position_takes_the_gain_of_its_pose_into_the_prediction() {
        // Reported at (1, 2), heard walking east at 0.1 m/s, 0.1 s later, at (1.02, 2).
        let at = |gain| {
            neighbour_position(
                Vec2::new(1.0, 2.0),
                Vec2::new(0.1, 0.0),
                0.1,
                Vec2::new(1.02, 2.0),
                gain,
            )
        };
        assert!((at(1.0) - Vec2::new(1.02, 2.0)).norm() < 1e-12, "as heard");
        assert!((at(0.0) - Vec2::new(1.01, 2.0)).norm() < 1e-12, "predicted");
        assert!(
            (at(0.2) - Vec2::new(1.012, 2.0)).norm() < 1e-12,
            "{}",
            at(0.2)
        );
    }

    #[test]
    fn an_unheard_neighbour_leaves_the_sum() {
        let n = [NeighbourError {
            weight: 1.0,
            error: Vec2::new(f64::NAN, 0.0),
        }];
        let u = consensus_term(0.5, Vec2::zeros(), Vec2::new(0.2, 0.0), &n);
        assert!((u - Vec2::new(-0.1, 0.0)).norm() < 1e-15);
    }
}
