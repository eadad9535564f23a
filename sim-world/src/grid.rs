//! A uniform spatial grid over robot positions, rebuilt every step by counting sort,
//! so that finding the robots near one robot costs O(1) on average instead of O(N).

use socioform_core::Vec2;

#[derive(Debug, Default, Clone)]
pub struct Grid {
    cell: f64,
    origin: Vec2,
    nx: usize,
    ny: usize,
    /// For each cell, where its robots start in `order`; one more entry at the end.
    starts: Vec<u32>,
    /// Robot indices sorted by cell.
    order: Vec<u32>,
    cell_of: Vec<u32>,
}

/// Most cells the grid allocates; a very spread-out world gets larger cells.
const MAX_CELLS: usize = 1 << 20;

impl Grid {
    /// Rebuilds the grid over `positions` with cells at least `cell` wide.
    pub fn rebuild(&mut self, positions: &[Vec2], cell: f64) {
        let n = positions.len();
        let mut lo = Vec2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = Vec2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in positions
            .iter()
            .filter(|p| p.x.is_finite() && p.y.is_finite())
        {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        if !lo.x.is_finite() {
            lo = Vec2::zeros();
            hi = Vec2::zeros();
        }
        let mut cell = cell.max(1e-3);
        let span = hi - lo;
        loop {
            let nx = (span.x / cell).floor() as usize + 1;
            let ny = (span.y / cell).floor() as usize + 1;
            if nx.saturating_mul(ny) <= MAX_CELLS {
                self.nx = nx;
                self.ny = ny;
                break;
            }
            cell *= 2.0;
        }
        self.cell = cell;
        self.origin = lo;
        let cells = self.nx * self.ny;
        self.starts.clear();
        self.starts.resize(cells + 1, 0);
        self.cell_of.clear();
        for p in positions {
            let c = self.cell_index(*p) as u32;
            self.cell_of.push(c);
            self.starts[c as usize + 1] += 1;
        }
        for k in 0..cells {
            self.starts[k + 1] += self.starts[k];
        }
        self.order.clear();
        self.order.resize(n, 0);
        let mut fill: Vec<u32> = self.starts[..cells].to_vec();
        for (i, &c) in self.cell_of.iter().enumerate() {
            let slot = &mut fill[c as usize];
            self.order[*slot as usize] = i as u32;
            *slot += 1;
        }
    }

    fn coords(&self, p: Vec2) -> (usize, usize) {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return (0, 0);
        }
        let cx = ((p.x - self.origin.x) / self.cell)
            .floor()
            .clamp(0.0, (self.nx - 1) as f64) as usize;
        let cy = ((p.y - self.origin.y) / self.cell)
            .floor()
            .clamp(0.0, (self.ny - 1) as f64) as usize;
        (cx, cy)
    }

    fn cell_index(&self, p: Vec2) -> usize {
        let (cx, cy) = self.coords(p);
        cy * self.nx + cx
    }

    /// Calls `f(j)` for every robot j in the cells around `p` that may lie within
    /// one cell width of it (a superset: the caller checks the distance).
    pub fn for_each_near(&self, p: Vec2, mut f: impl FnMut(usize)) {
        if self.nx == 0 {
            return;
        }
        let (cx, cy) = self.coords(p);
        let x0 = cx.saturating_sub(1);
        let x1 = (cx + 1).min(self.nx - 1);
        let y0 = cy.saturating_sub(1);
        let y1 = (cy + 1).min(self.ny - 1);
        for y in y0..=y1 {
            let row = y * self.nx;
            let a = self.starts[row + x0] as usize;
            let b = self.starts[row + x1 + 1] as usize;
            for &j in &self.order[a..b] {
                f(j as usize);
            }
        }
    }

    /// The cell width in use.
    pub fn cell_width(&self) -> f64 {
        self.cell
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn near_finds_every_robot_within_a_cell_width() {
        let mut pts = Vec::new();
        let mut s: u64 = 7;
        for _ in 0..500 {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let x = (s >> 11) as f64 / (1u64 << 53) as f64 * 30.0;
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let y = (s >> 11) as f64 / (1u64 << 53) as f64 * 10.0;
            pts.push(Vec2::new(x, y));
        }
        let mut g = Grid::default();
        g.rebuild(&pts, 0.9);
        for (i, p) in pts.iter().enumerate() {
            let mut found = Vec::new();
            g.for_each_near(*p, |j| found.push(j));
            for (j, q) in pts.iter().enumerate() {
                if (p - q).norm() <= 0.9 {
                    assert!(found.contains(&j), "{i} misses {j}");
                }
            }
        }
    }
}
