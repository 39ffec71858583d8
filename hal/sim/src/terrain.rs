//! The evaluation terrains of the paper's Table I, built from collision primitives.
//!
//! A single terrain is one 5 m × 5 m tile (DribbleBot's `terrain_length` × `terrain_width`,
//! configurable) centred on the world origin, where the robot starts, as in the environment the
//! paper's protocol comes from: the trial's boundary is the tile's edge in whichever direction
//! the robot goes. So that every direction meets the same terrain, the tiles are the
//! legged_gym pyramids around a flat central platform: ramp up is a square bowl rising outward
//! with the slope, ramp down a square pyramid falling outward, stair descent square rings
//! stepping down outward; rough ground is a height field of seeded uniform random elevations.
//! Beyond the tile, flat ground at the tile's edge height reaches out to
//! [`TerrainParams::world_half_m`] (50 m: 20 s at 2 m/s in any direction stays on the floor).
//!
//! The cross-terrain course chains stair descent, ramp down, rough, ramp up and flat along +x
//! (straight slopes and steps there), entered from a flat apron at x < 0 where the robot starts
//! facing +x, and left onto a flat run-out; its boundary is the last tile's far edge.

use serde::{Deserialize, Serialize};
use std::fmt::Write;

/// One of the paper's terrains, or the course that chains them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TerrainKind {
    /// Level ground.
    Flat,
    /// A constant upward slope.
    RampUp,
    /// A constant downward slope.
    RampDown,
    /// Random elevations.
    Rough,
    /// A descending staircase.
    Stairs,
    /// Stairs, ramp down, rough, ramp up, flat, end to end.
    Course,
}

impl TerrainKind {
    /// The five single terrains, in the paper's order.
    pub const SINGLE: [TerrainKind; 5] = [
        TerrainKind::Flat,
        TerrainKind::RampUp,
        TerrainKind::RampDown,
        TerrainKind::Rough,
        TerrainKind::Stairs,
    ];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            TerrainKind::Flat => "flat",
            TerrainKind::RampUp => "ramp_up",
            TerrainKind::RampDown => "ramp_down",
            TerrainKind::Rough => "rough",
            TerrainKind::Stairs => "stairs",
            TerrainKind::Course => "course",
        }
    }

    /// Parse a command-line name.
    pub fn from_name(name: &str) -> Option<Self> {
        [Self::SINGLE.as_slice(), &[TerrainKind::Course]]
            .concat()
            .into_iter()
            .find(|t| t.name() == name)
    }

    /// The tiles this terrain is made of, in order along +x.
    pub fn tiles(self) -> &'static [TerrainKind] {
        match self {
            TerrainKind::Flat => &[TerrainKind::Flat],
            TerrainKind::RampUp => &[TerrainKind::RampUp],
            TerrainKind::RampDown => &[TerrainKind::RampDown],
            TerrainKind::Rough => &[TerrainKind::Rough],
            TerrainKind::Stairs => &[TerrainKind::Stairs],
            TerrainKind::Course => &[
                TerrainKind::Stairs,
                TerrainKind::RampDown,
                TerrainKind::Rough,
                TerrainKind::RampUp,
                TerrainKind::Flat,
            ],
        }
    }
}

/// Where the robot starts on the course: on the apron, this far before the first tile, m.
pub const COURSE_START_X_M: f64 = -1.0;

/// Grid spacing of the ramp height fields, m (DribbleBot's `horizontal_scale`).
const RAMP_CELL_M: f64 = 0.05;

/// Most points per side of the ramp height field: MuJoCo's XML reader rejects the elevation
/// attribute of an 801 × 801 field (a 40 m tile at 5 cm); 201 (the 10 m tile at 5 cm) loads,
/// so larger tiles get coarser cells.
const RAMP_MAX_POINTS: usize = 201;

/// Terrain parameters; the defaults are the paper's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerrainParams {
    /// Tile length along x and width along y, m.
    pub tile_size_m: f64,
    /// Side of the flat platform at the centre of a single ramp or stair tile, m.
    pub platform_m: f64,
    /// Half-size of the flat ground around a single tile, m.
    pub world_half_m: f64,
    /// Ramp slope magnitude (rise over run) for ramp up and ramp down.
    pub ramp_slope: f64,
    /// Rough terrain: difference between the highest and the lowest point, m.
    pub rough_elevation_range_m: f64,
    /// Rough terrain: spacing of the random elevation grid, m.
    pub rough_cell_m: f64,
    /// Rough terrain: seed of the elevation map (fixed per map, not per trial).
    pub rough_seed: u64,
    /// Stair step height, m.
    pub stair_height_m: f64,
    /// Stair tread (step width along x), m.
    pub stair_tread_m: f64,
    /// Length of the flat apron before the first tile and the run-out after the last, m.
    pub apron_m: f64,
    /// Ground friction coefficient.
    pub friction: f64,
}

impl Default for TerrainParams {
    fn default() -> Self {
        Self {
            tile_size_m: 5.0,
            platform_m: 1.0,
            world_half_m: 50.0,
            ramp_slope: 0.1,
            rough_elevation_range_m: 0.1,
            rough_cell_m: 0.25,
            rough_seed: 7,
            stair_height_m: 0.05,
            stair_tread_m: 0.5,
            apron_m: 4.0,
            friction: 1.0,
        }
    }
}

/// A tile placed in the world.
#[derive(Clone, Debug, PartialEq)]
pub struct PlacedTile {
    /// What it is.
    pub kind: TerrainKind,
    /// Where it starts along x, m.
    pub x_start_m: f64,
    /// Ground height where it starts, m.
    pub z_start_m: f64,
    /// Ground height where it ends, m.
    pub z_end_m: f64,
}

/// A built terrain: its tiles, the analytic height of its surface, and its MJCF.
#[derive(Clone, Debug, PartialEq)]
pub struct Terrain {
    /// The terrain built.
    pub kind: TerrainKind,
    /// Parameters used.
    pub params: TerrainParams,
    /// Tiles in order along +x.
    pub tiles: Vec<PlacedTile>,
    /// Rough-terrain elevations as written to the MJCF `elevation` attribute, row-major,
    /// normalised to [0, 1]. MuJoCo puts the first row at +y, so row k lies at
    /// y = +half − k·cell; `height_at` reads it the same way (checked by ray casts in tests).
    rough_elevation: Vec<f64>,
    rough_points: usize,
}

/// The run of a tile's slope or stairs: the whole tile on the course, from the platform's edge
/// to the tile's on a centred tile, m.
fn tile_run_m(centred: bool, p: &TerrainParams) -> f64 {
    if centred {
        0.5 * (p.tile_size_m - p.platform_m)
    } else {
        p.tile_size_m
    }
}

/// Steps of a stair tile.
fn stair_steps(centred: bool, p: &TerrainParams) -> usize {
    (tile_run_m(centred, p) / p.stair_tread_m).round() as usize
}

/// The height change a tile makes from its start (the centre of a centred tile) to its end.
fn tile_rise_m(kind: TerrainKind, centred: bool, p: &TerrainParams) -> f64 {
    match kind {
        TerrainKind::Flat | TerrainKind::Rough | TerrainKind::Course => 0.0,
        TerrainKind::RampUp => p.ramp_slope * tile_run_m(centred, p),
        TerrainKind::RampDown => -p.ramp_slope * tile_run_m(centred, p),
        TerrainKind::Stairs => -p.stair_height_m * stair_steps(centred, p) as f64,
    }
}

/// SplitMix64: a tiny seeded generator for the elevation map, so the map depends on nothing
/// but its seed.
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Terrain {
    /// Lay out `kind` with `params`. Heights are chosen so the lowest ground is at z = 0.
    pub fn build(kind: TerrainKind, params: TerrainParams) -> Self {
        let mut z = 0.0;
        let mut lowest: f64 = 0.0;
        let mut tiles = Vec::new();
        let centred = kind != TerrainKind::Course;
        let first_x_m = if centred {
            -0.5 * params.tile_size_m
        } else {
            0.0
        };
        for (i, &tile) in kind.tiles().iter().enumerate() {
            let rise = tile_rise_m(tile, centred, &params);
            tiles.push(PlacedTile {
                kind: tile,
                x_start_m: first_x_m + i as f64 * params.tile_size_m,
                z_start_m: z,
                z_end_m: z + rise,
            });
            z += rise;
            lowest = lowest.min(z);
        }
        for t in &mut tiles {
            t.z_start_m -= lowest;
            t.z_end_m -= lowest;
        }
        let rough_points = (params.tile_size_m / params.rough_cell_m).round() as usize + 1;
        let mut state = params.rough_seed;
        let raw: Vec<f64> = (0..rough_points * rough_points)
            .map(|_| (splitmix64(&mut state) >> 11) as f64 / (1u64 << 53) as f64)
            .collect();
        let (lo, hi) = raw
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        let rough_elevation = raw.iter().map(|v| (v - lo) / (hi - lo)).collect();
        Self {
            kind,
            params,
            tiles,
            rough_elevation,
            rough_points,
        }
    }

    /// Whether this is a single tile centred on the origin (every terrain but the course).
    pub fn is_centred(&self) -> bool {
        self.kind != TerrainKind::Course
    }

    /// Where the robot starts, (x, y) in m: the tile centre, or on the course's apron.
    pub fn start_xy_m(&self) -> [f64; 2] {
        if self.is_centred() {
            [0.0, 0.0]
        } else {
            [COURSE_START_X_M, 0.0]
        }
    }

    /// Where the terrain ends along +x, m (a single tile's edge; the course's boundary).
    pub fn end_x_m(&self) -> f64 {
        self.tiles[0].x_start_m + self.tiles.len() as f64 * self.params.tile_size_m
    }

    /// How many of the course's tiles lie wholly behind `x_m` (the demo's "tiles the ball
    /// crossed"); `None` on a single tile, which has no direction to cross in.
    pub fn course_tiles_behind(&self, x_m: f64) -> Option<usize> {
        let crossed = ((x_m - self.tiles[0].x_start_m) / self.params.tile_size_m).floor();
        (!self.is_centred()).then(|| (crossed.max(0.0) as usize).min(self.tiles.len()))
    }

    /// Ground height at the start (the apron), m.
    pub fn start_height_m(&self) -> f64 {
        self.tiles[0].z_start_m
    }

    /// Half-width of the terrain along y, m.
    pub fn half_width_m(&self) -> f64 {
        0.5 * self.params.tile_size_m
    }

    /// The tile covering `x_m` (and, for a single tile, `y_m`), if any.
    pub fn tile_at(&self, x_m: f64, y_m: f64) -> Option<&PlacedTile> {
        if self.is_centred() && y_m.abs() >= self.half_width_m() {
            return None;
        }
        let i = ((x_m - self.tiles[0].x_start_m) / self.params.tile_size_m).floor();
        (i >= 0.0).then(|| self.tiles.get(i as usize)).flatten()
    }

    /// Analytic surface height at (x, y), m. Rough tiles use bilinear interpolation of the grid
    /// (MuJoCo triangulates it, so this is within a few millimetres there).
    pub fn height_at(&self, x_m: f64, y_m: f64) -> f64 {
        if self.is_centred() {
            return self.centred_height_m(x_m, y_m);
        }
        let p = &self.params;
        let Some(tile) = self.tile_at(x_m, y_m) else {
            return if x_m < 0.0 {
                self.start_height_m()
            } else {
                self.tiles.last().map_or(0.0, |t| t.z_end_m)
            };
        };
        let u = x_m - tile.x_start_m;
        match tile.kind {
            TerrainKind::Flat | TerrainKind::Course => tile.z_start_m,
            TerrainKind::RampUp | TerrainKind::RampDown => {
                tile.z_start_m + (tile.z_end_m - tile.z_start_m) * u / p.tile_size_m
            }
            TerrainKind::Stairs => {
                tile.z_start_m - p.stair_height_m * (u / p.stair_tread_m).floor()
            }
            TerrainKind::Rough => self.rough_height_m(tile, u, y_m),
        }
    }

    /// The highest ground within `radius_m` of (x, y) (a 9 × 9 grid), m: where a robot's feet
    /// may land when it is placed there.
    pub fn max_height_around_m(&self, x_m: f64, y_m: f64, radius_m: f64) -> f64 {
        let mut highest = f64::MIN;
        for i in 0..9 {
            for j in 0..9 {
                let dx = radius_m * (f64::from(i) / 4.0 - 1.0);
                let dy = radius_m * (f64::from(j) / 4.0 - 1.0);
                highest = highest.max(self.height_at(x_m + dx, y_m + dy));
            }
        }
        highest
    }

    /// Height on a centred tile: a function of the Chebyshev distance from the centre, or the
    /// rough grid; the edge height beyond the tile.
    fn centred_height_m(&self, x_m: f64, y_m: f64) -> f64 {
        let p = &self.params;
        let tile = &self.tiles[0];
        let half = 0.5 * p.tile_size_m;
        let c = x_m.abs().max(y_m.abs());
        if c >= half {
            return tile.z_end_m;
        }
        let from_platform = (c - 0.5 * p.platform_m).max(0.0);
        match tile.kind {
            TerrainKind::Flat | TerrainKind::Course => tile.z_start_m,
            TerrainKind::RampUp | TerrainKind::RampDown => {
                let run = tile_run_m(true, p);
                tile.z_start_m + (tile.z_end_m - tile.z_start_m) * (from_platform / run).min(1.0)
            }
            TerrainKind::Stairs => {
                let steps = (from_platform / p.stair_tread_m)
                    .ceil()
                    .min(stair_steps(true, p) as f64);
                tile.z_start_m - p.stair_height_m * steps
            }
            TerrainKind::Rough => self.rough_height_m(tile, x_m - tile.x_start_m, y_m),
        }
    }

    /// Height on a rough tile, `u_m` from its start along x.
    fn rough_height_m(&self, tile: &PlacedTile, u_m: f64, y_m: f64) -> f64 {
        let p = &self.params;
        let n = self.rough_points;
        let gx = (u_m / p.rough_cell_m).clamp(0.0, (n - 1) as f64);
        let gy = ((0.5 * p.tile_size_m - y_m) / p.rough_cell_m).clamp(0.0, (n - 1) as f64);
        let (ix, iy) = (
            (gx.floor() as usize).min(n - 2),
            (gy.floor() as usize).min(n - 2),
        );
        let (fx, fy) = (gx - ix as f64, gy - iy as f64);
        let e = |cx: usize, cy: usize| self.rough_elevation[cy * n + cx];
        let h = e(ix, iy) * (1.0 - fx) * (1.0 - fy)
            + e(ix + 1, iy) * fx * (1.0 - fy)
            + e(ix, iy + 1) * (1.0 - fx) * fy
            + e(ix + 1, iy + 1) * fx * fy;
        self.rough_base_m(tile) + h * p.rough_elevation_range_m
    }

    /// Rough tiles are centred on their level: elevations span level ± range/2.
    fn rough_base_m(&self, tile: &PlacedTile) -> f64 {
        tile.z_start_m - 0.5 * self.params.rough_elevation_range_m
    }

    /// The lowest point of any surface, m: the catch floor is placed below it.
    fn floor_m(&self) -> f64 {
        -self.params.rough_elevation_range_m - 0.5
    }

    /// MJCF `<asset>` children this terrain needs.
    pub fn write_assets(&self, out: &mut String) {
        if self.tiles.iter().any(|t| t.kind == TerrainKind::Rough) {
            let n = self.rough_points;
            let half = 0.5 * self.params.tile_size_m;
            let _ = write!(
                out,
                "    <hfield name=\"rough\" nrow=\"{n}\" ncol=\"{n}\" size=\"{half} {half} {} 0.2\" elevation=\"",
                self.params.rough_elevation_range_m
            );
            for (i, e) in self.rough_elevation.iter().enumerate() {
                let _ = write!(out, "{}{e:.6}", if i == 0 { "" } else { " " });
            }
            out.push_str("\"/>\n");
        }
        if let Some((tile, rise)) = self.centred_ramp() {
            let half = 0.5 * self.params.tile_size_m;
            let n =
                ((self.params.tile_size_m / RAMP_CELL_M).round() as usize + 1).min(RAMP_MAX_POINTS);
            let cell_m = self.params.tile_size_m / (n - 1) as f64;
            let low = tile.z_start_m.min(tile.z_end_m);
            let _ = write!(
                out,
                "    <hfield name=\"slope\" nrow=\"{n}\" ncol=\"{n}\" size=\"{half} {half} {} 0.1\" elevation=\"",
                rise.abs()
            );
            for row in 0..n {
                for col in 0..n {
                    let x = -half + col as f64 * cell_m;
                    let y = half - row as f64 * cell_m;
                    let e = (self.height_at(x, y) - low) / rise.abs();
                    let sep = if row == 0 && col == 0 { "" } else { " " };
                    let _ = write!(out, "{sep}{e:.6}");
                }
            }
            out.push_str("\"/>\n");
        }
    }

    /// A centred ramp tile and its rise, centre to edge.
    fn centred_ramp(&self) -> Option<(&PlacedTile, f64)> {
        let tile = &self.tiles[0];
        let ramp = matches!(tile.kind, TerrainKind::RampUp | TerrainKind::RampDown);
        let rise = tile.z_end_m - tile.z_start_m;
        (self.is_centred() && ramp && rise != 0.0).then_some((tile, rise))
    }

    /// MJCF `<worldbody>` geoms of the terrain. Geoms get the terrain's collision class.
    pub fn write_geoms(&self, out: &mut String) {
        if self.is_centred() {
            self.write_centred_geoms(out);
        } else {
            self.write_course_geoms(out);
        }
        let _ = writeln!(
            out,
            "    <geom name=\"catch_floor\" class=\"terrain\" type=\"plane\" pos=\"0 0 {}\" size=\"200 200 0.1\"/>",
            self.floor_m() - 0.01
        );
    }

    /// A single tile at the origin inside flat ground at its edge height.
    fn write_centred_geoms(&self, out: &mut String) {
        let p = &self.params;
        let tile = &self.tiles[0];
        let (half, world) = (0.5 * p.tile_size_m, p.world_half_m.max(0.5 * p.tile_size_m));
        let floor = self.floor_m();
        let mut boxes = 0usize;
        let mut ground = |out: &mut String, x: [f64; 2], y: [f64; 2], top: f64| {
            let (cx, hx) = (0.5 * (x[0] + x[1]), 0.5 * (x[1] - x[0]));
            let (cy, hy) = (0.5 * (y[0] + y[1]), 0.5 * (y[1] - y[0]));
            let (cz, hz) = (0.5 * (top + floor), 0.5 * (top - floor));
            let _ = writeln!(
                out,
                "    <geom name=\"ground{boxes}\" class=\"terrain\" type=\"box\" pos=\"{cx} {cy} {cz}\" size=\"{hx} {hy} {hz}\"/>"
            );
            boxes += 1;
        };
        // The surrounding ground: east, west, north, south of the tile.
        let edge = tile.z_end_m;
        ground(out, [half, world], [-world, world], edge);
        ground(out, [-world, -half], [-world, world], edge);
        ground(out, [-half, half], [half, world], edge);
        ground(out, [-half, half], [-world, -half], edge);
        match tile.kind {
            TerrainKind::Flat | TerrainKind::Course => {
                ground(out, [-half, half], [-half, half], tile.z_start_m);
            }
            TerrainKind::Stairs => {
                // Nested squares, each a step lower and a tread wider: their union is the
                // stair pyramid.
                for k in 0..=stair_steps(true, p) {
                    let a = (0.5 * p.platform_m + k as f64 * p.stair_tread_m).min(half);
                    let top = tile.z_start_m - p.stair_height_m * k as f64;
                    ground(out, [-a, a], [-a, a], top);
                }
            }
            TerrainKind::RampUp | TerrainKind::RampDown => {
                let low = tile.z_start_m.min(tile.z_end_m);
                let _ = writeln!(
                    out,
                    "    <geom name=\"slope\" class=\"terrain\" type=\"hfield\" hfield=\"slope\" pos=\"0 0 {low}\"/>"
                );
            }
            TerrainKind::Rough => {
                let _ = writeln!(
                    out,
                    "    <geom name=\"rough\" class=\"terrain\" type=\"hfield\" hfield=\"rough\" pos=\"0 0 {}\"/>",
                    self.rough_base_m(tile)
                );
                ground(
                    out,
                    [-half, half],
                    [-half, half],
                    self.rough_base_m(tile) - 0.01,
                );
            }
        }
    }

    /// The course: apron, the tiles along +x, run-out.
    fn write_course_geoms(&self, out: &mut String) {
        let p = &self.params;
        let half_w = 0.5 * p.tile_size_m;
        let floor = self.floor_m();
        let mut boxes = 0usize;
        let mut flat_box = |out: &mut String, x0: f64, x1: f64, top: f64| {
            let (cx, hx) = (0.5 * (x0 + x1), 0.5 * (x1 - x0));
            let (cz, hz) = (0.5 * (top + floor), 0.5 * (top - floor));
            let _ = writeln!(
                out,
                "    <geom name=\"ground{boxes}\" class=\"terrain\" type=\"box\" pos=\"{cx} 0 {cz}\" size=\"{hx} {half_w} {hz}\"/>"
            );
            boxes += 1;
        };
        flat_box(out, -p.apron_m, 0.0, self.start_height_m());
        for tile in &self.tiles {
            let x0 = tile.x_start_m;
            let x1 = x0 + p.tile_size_m;
            match tile.kind {
                TerrainKind::Flat | TerrainKind::Course => flat_box(out, x0, x1, tile.z_start_m),
                TerrainKind::Stairs => {
                    let steps = (p.tile_size_m / p.stair_tread_m).round() as usize;
                    for k in 0..steps {
                        let top = tile.z_start_m - p.stair_height_m * k as f64;
                        let sx0 = x0 + k as f64 * p.stair_tread_m;
                        flat_box(out, sx0, sx0 + p.stair_tread_m, top);
                    }
                }
                TerrainKind::RampUp | TerrainKind::RampDown => {
                    // A tilted plate whose top face runs exactly from (x0, z_start) to
                    // (x1, z_end); a box under its low end fills the gap to the floor.
                    let rise = tile.z_end_m - tile.z_start_m;
                    let angle = (rise / p.tile_size_m).atan();
                    let half_len = 0.5 * (p.tile_size_m * p.tile_size_m + rise * rise).sqrt();
                    let thickness = 0.05;
                    let (s, c) = angle.sin_cos();
                    let top_mid = [0.5 * (x0 + x1), 0.5 * (tile.z_start_m + tile.z_end_m)];
                    // Centre = top-face midpoint minus half the thickness along the face normal.
                    let centre = [top_mid[0] + thickness * s, top_mid[1] - thickness * c];
                    let half_angle = -0.5 * angle;
                    let _ = writeln!(
                        out,
                        "    <geom name=\"ramp{x0}\" class=\"terrain\" type=\"box\" pos=\"{} 0 {}\" quat=\"{} 0 {} 0\" size=\"{half_len} {half_w} {thickness}\"/>",
                        centre[0],
                        centre[1],
                        half_angle.cos(),
                        half_angle.sin()
                    );
                    flat_box(
                        out,
                        x0,
                        x1,
                        tile.z_start_m.min(tile.z_end_m) - 2.0 * thickness,
                    );
                }
                TerrainKind::Rough => {
                    let _ = writeln!(
                        out,
                        "    <geom name=\"rough{x0}\" class=\"terrain\" type=\"hfield\" hfield=\"rough\" pos=\"{} 0 {}\"/>",
                        x0 + 0.5 * p.tile_size_m,
                        self.rough_base_m(tile)
                    );
                    flat_box(out, x0, x1, self.rough_base_m(tile) - 0.01);
                }
            }
        }
        let end = self.end_x_m();
        flat_box(
            out,
            end,
            end + p.apron_m,
            self.tiles.last().map_or(0.0, |t| t.z_end_m),
        );
    }
}
