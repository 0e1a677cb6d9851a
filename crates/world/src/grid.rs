//! The occupancy grid and its connectivity.

use crate::geometry::Point;

/// The map size of the paper and of lodestar's default config.
pub const DEFAULT_SIZE: u32 = 201;

/// A 2-D occupancy grid: cell (x, y) is `cells[y * width + x]`, `true` is an obstacle.
///
/// Cells outside the grid count as obstacles, so planners never leave the map.
#[derive(Clone, PartialEq, Eq, Hash)]
pub struct Grid {
    width: u32,
    height: u32,
    cells: Vec<bool>,
}

impl std::fmt::Debug for Grid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Grid")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("obstacle_fraction", &self.obstacle_fraction())
            .finish()
    }
}

impl Grid {
    /// An all-free grid.
    ///
    /// # Panics
    /// If either side is zero.
    pub fn new(width: u32, height: u32) -> Self {
        assert!(width > 0 && height > 0, "grid sides must be positive");
        Self { width, height, cells: vec![false; width as usize * height as usize] }
    }

    /// A grid from row-major cells (`true` = obstacle); `None` if the length does not match.
    pub fn from_cells(width: u32, height: u32, cells: Vec<bool>) -> Option<Self> {
        (width > 0 && height > 0 && cells.len() == width as usize * height as usize).then_some(Self {
            width,
            height,
            cells,
        })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// Row-major cells, `true` = obstacle.
    pub fn cells(&self) -> &[bool] {
        &self.cells
    }

    /// Whether cell (x, y) is an obstacle; anything off the map is.
    #[inline]
    pub fn is_obstacle(&self, x: i64, y: i64) -> bool {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return true;
        }
        self.cells[y as usize * self.width as usize + x as usize]
    }

    #[inline]
    pub fn set(&mut self, x: u32, y: u32, obstacle: bool) {
        let i = y as usize * self.width as usize + x as usize;
        self.cells[i] = obstacle;
    }

    /// The `width × height` cells from (x0, y0): a crop of this grid, clipped cells off the map
    /// being obstacles as they read here.
    ///
    /// # Panics
    /// If either side is zero.
    pub fn window(&self, x0: u32, y0: u32, width: u32, height: u32) -> Grid {
        let mut out = Grid::new(width, height);
        for y in 0..height {
            for x in 0..width {
                out.set(x, y, self.is_obstacle(x0 as i64 + x as i64, y0 as i64 + y as i64));
            }
        }
        out
    }

    /// Marks every cell of the half-open rectangle `[x0, x1) × [y0, y1)` (clipped to the map).
    pub fn fill_rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, obstacle: bool) {
        let (x0, x1) = (x0.max(0), x1.min(self.width as i64));
        let (y0, y1) = (y0.max(0), y1.min(self.height as i64));
        for y in y0..y1 {
            for x in x0..x1 {
                self.set(x as u32, y as u32, obstacle);
            }
        }
    }

    /// Whether the continuous point lies on the map and in a free cell.
    pub fn is_free_point(&self, p: Point) -> bool {
        self.contains(p) && !self.is_obstacle(p.x.floor() as i64, p.y.floor() as i64)
    }

    /// Whether the continuous point lies inside `[0, width) × [0, height)`.
    pub fn contains(&self, p: Point) -> bool {
        p.x >= 0.0 && p.y >= 0.0 && p.x < self.width as f64 && p.y < self.height as f64
    }

    pub fn obstacle_fraction(&self) -> f64 {
        self.cells.iter().filter(|&&c| c).count() as f64 / self.cells.len() as f64
    }

    pub fn free_cell_count(&self) -> usize {
        self.cells.iter().filter(|&&c| !c).count()
    }

    /// Labels of the free space's connected components, or `u32::MAX` for obstacles.
    ///
    /// Free cells are joined through shared edges only: two free cells that touch at a corner
    /// between two obstacle cells are not joined, because no path may squeeze through that corner.
    /// Cells that touch at a corner with a free cell beside them are joined through that cell
    /// anyway, so 4-connectivity is exactly connectivity by continuous paths.
    pub fn components(&self) -> Components {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut labels = vec![u32::MAX; w * h];
        let mut sizes = Vec::new();
        let mut stack = Vec::new();
        for start in 0..w * h {
            if self.cells[start] || labels[start] != u32::MAX {
                continue;
            }
            let label = sizes.len() as u32;
            let mut size = 0usize;
            labels[start] = label;
            stack.push(start);
            while let Some(i) = stack.pop() {
                size += 1;
                let (x, y) = (i % w, i / w);
                let mut visit = |j: usize| {
                    if !self.cells[j] && labels[j] == u32::MAX {
                        labels[j] = label;
                        stack.push(j);
                    }
                };
                if x > 0 {
                    visit(i - 1);
                }
                if x + 1 < w {
                    visit(i + 1);
                }
                if y > 0 {
                    visit(i - w);
                }
                if y + 1 < h {
                    visit(i + w);
                }
            }
            sizes.push(size);
        }
        Components { width: self.width, labels, sizes }
    }
}

/// Connected components of a grid's free space (see [`Grid::components`]).
#[derive(Debug, Clone)]
pub struct Components {
    width: u32,
    labels: Vec<u32>,
    sizes: Vec<usize>,
}

impl Components {
    /// The component of the cell holding `p`, if it is a free cell on the map.
    pub fn label_of(&self, p: Point) -> Option<u32> {
        if p.x < 0.0 || p.y < 0.0 {
            return None;
        }
        let (x, y) = (p.x as usize, p.y as usize);
        if x >= self.width as usize {
            return None;
        }
        let label = *self.labels.get(y * self.width as usize + x)?;
        (label != u32::MAX).then_some(label)
    }

    /// Whether a continuous path joins the two points.
    pub fn connected(&self, a: Point, b: Point) -> bool {
        matches!((self.label_of(a), self.label_of(b)), (Some(x), Some(y)) if x == y)
    }

    /// Number of cells in each component.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_map_is_obstacle() {
        let g = Grid::new(3, 2);
        assert!(g.is_obstacle(-1, 0));
        assert!(g.is_obstacle(3, 0));
        assert!(g.is_obstacle(0, 2));
        assert!(!g.is_obstacle(2, 1));
    }

    #[test]
    fn a_window_copies_its_cells_and_walls_off_the_map() {
        let mut g = Grid::new(4, 3);
        g.set(2, 1, true);
        let w = g.window(1, 1, 2, 2);
        assert_eq!((w.width(), w.height()), (2, 2));
        assert_eq!(w.cells(), &[false, true, false, false]);
        let past = g.window(3, 2, 2, 2);
        assert_eq!(past.cells(), &[false, true, true, true]);
    }

    #[test]
    fn diagonal_squeeze_does_not_connect() {
        // . #
        // # .
        let mut g = Grid::new(2, 2);
        g.set(1, 0, true);
        g.set(0, 1, true);
        let c = g.components();
        assert!(!c.connected(Point::new(0.5, 0.5), Point::new(1.5, 1.5)));
        g.set(0, 1, false);
        assert!(g.components().connected(Point::new(0.5, 0.5), Point::new(1.5, 1.5)));
    }
}
