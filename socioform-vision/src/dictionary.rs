//! The markers of OpenCV's DICT_4X4_50: 50 patterns of 4 × 4 bits inside a
//! one-cell black border (6 × 6 cells in all).

use opencv::aruco;
use opencv::core::{Mat, MatTraitConst};

use crate::CvError;

/// Cells per side, border included.
pub const CELLS: usize = 6;

/// The dictionary: for every id, 6 × 6 cells (row-major, row 0 at the top of the
/// marker image), true for white.
#[derive(Debug, Clone)]
pub struct Dictionary {
    pub cells: Vec<[[bool; CELLS]; CELLS]>,
}

/// OpenCV's DICT_4X4_50.
pub fn opencv_dictionary() -> Result<opencv::core::Ptr<aruco::Dictionary>, CvError> {
    Ok(aruco::get_predefined_dictionary(
        aruco::PREDEFINED_DICTIONARY_NAME::DICT_4X4_50,
    )?)
}

impl Dictionary {
    /// Reads every marker's cells from OpenCV's own drawing of it.
    pub fn load() -> Result<Dictionary, CvError> {
        let dict = opencv_dictionary()?;
        let mut cells = Vec::new();
        for id in 0..50 {
            let mut img = Mat::default();
            aruco::draw_marker(&dict, id, CELLS as i32, &mut img, 1)?;
            let mut m = [[false; CELLS]; CELLS];
            for (r, row) in m.iter_mut().enumerate() {
                for (c, cell) in row.iter_mut().enumerate() {
                    *cell = *img.at_2d::<u8>(r as i32, c as i32)? > 127;
                }
            }
            cells.push(m);
        }
        Ok(Dictionary { cells })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_marker_has_a_black_border_and_they_differ() {
        let d = Dictionary::load().expect("dictionary");
        assert_eq!(d.cells.len(), 50);
        for m in &d.cells {
            for (k, row) in m.iter().enumerate() {
                assert!(!m[0][k] && !m[CELLS - 1][k] && !row[0] && !row[CELLS - 1]);
            }
        }
        for a in 0..50 {
            for b in a + 1..50 {
                assert_ne!(d.cells[a], d.cells[b], "{a} and {b}");
            }
        }
    }
}
