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
    fn an_unheard_neighbour_leaves_the_sum() {
        let n = [NeighbourError {
            weight: 1.0,
            error: Vec2::new(f64::NAN, 0.0),
        }];
        let u = consensus_term(0.5, Vec2::zeros(), Vec2::new(0.2, 0.0), &n);
        assert!((u - Vec2::new(-0.1, 0.0)).norm() < 1e-15);
    }
}
