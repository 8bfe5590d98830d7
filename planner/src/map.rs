//! The known map: what the robot knows of where it drives before the run starts, as the
//! observation's obstacle channel ([`crate::observation`]) and route guidance read it.
//!
//! Today that is a hall: four axis-aligned inner wall faces. The simulator's hall
//! (`sang_drivers::sim::World`) hands its walls over as one (`World::map`); a recording carries
//! them in its metadata. `Copy` and fixed-size, so a stage holds it by value and nothing is
//! allocated.

/// The hall's inner wall faces, metres in the map frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnownMap {
    pub x_min: f32,
    pub y_min: f32,
    pub x_max: f32,
    pub y_max: f32,
}

impl KnownMap {
    /// A hall with the given inner faces.
    pub const fn new(x_min: f32, y_min: f32, x_max: f32, y_max: f32) -> Self {
        Self { x_min, y_min, x_max, y_max }
    }

    /// Extent along x, metres.
    pub fn width(&self) -> f32 {
        self.x_max - self.x_min
    }

    /// Extent along y, metres.
    pub fn depth(&self) -> f32 {
        self.y_max - self.y_min
    }

    /// Distance from `(x, y)` to the nearest wall face; negative outside the hall.
    pub fn wall_clearance(&self, x: f32, y: f32) -> f32 {
        (x - self.x_min).min(self.x_max - x).min(y - self.y_min).min(self.y_max - y)
    }
}
