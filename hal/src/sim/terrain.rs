//! The evaluation terrains of the paper's Table I, built from collision primitives.
//!
//! Every terrain is a 10 m × 10 m tile along +x (configurable), entered from a flat apron at
//! x < 0 and left onto a flat run-out; the robot starts on the apron facing +x and the terrain
//! boundary is the tile's far edge. Flat ground, ramps and stairs are boxes, so their geometry
//! is exact; rough ground is a height field of seeded uniform random elevations. The
//! cross-terrain course chains stair descent, ramp down, rough, ramp up and flat.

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

/// Terrain parameters; the defaults are the paper's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerrainParams {
    /// Tile length along x and width along y, m.
    pub tile_size_m: f64,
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
            tile_size_m: 10.0,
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

/// The height change a tile makes from its start to its end.
fn tile_rise_m(kind: TerrainKind, p: &TerrainParams) -> f64 {
    match kind {
        TerrainKind::Flat | TerrainKind::Rough | TerrainKind::Course => 0.0,
        TerrainKind::RampUp => p.ramp_slope * p.tile_size_m,
        TerrainKind::RampDown => -p.ramp_slope * p.tile_size_m,
        TerrainKind::Stairs => -p.stair_height_m * (p.tile_size_m / p.stair_tread_m).round(),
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
        for (i, &tile) in kind.tiles().iter().enumerate() {
            let rise = tile_rise_m(tile, &params);
            tiles.push(PlacedTile {
                kind: tile,
                x_start_m: i as f64 * params.tile_size_m,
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

    /// Where the terrain ends along x: the boundary a trial must reach, m.
    pub fn end_x_m(&self) -> f64 {
        self.tiles.len() as f64 * self.params.tile_size_m
    }

    /// Ground height at the start (the apron), m.
    pub fn start_height_m(&self) -> f64 {
        self.tiles[0].z_start_m
    }

    /// Half-width of the terrain along y, m.
    pub fn half_width_m(&self) -> f64 {
        0.5 * self.params.tile_size_m
    }

    /// The tile covering `x_m`, if any.
    pub fn tile_at(&self, x_m: f64) -> Option<&PlacedTile> {
        let i = (x_m / self.params.tile_size_m).floor();
        (i >= 0.0).then(|| self.tiles.get(i as usize)).flatten()
    }

    /// Analytic surface height at (x, y), m. Rough tiles use bilinear interpolation of the grid
    /// (MuJoCo triangulates it, so this is within a few millimetres there).
    pub fn height_at(&self, x_m: f64, y_m: f64) -> f64 {
        let p = &self.params;
        let Some(tile) = self.tile_at(x_m) else {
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
            TerrainKind::Rough => {
                let n = self.rough_points;
                let gx = (u / p.rough_cell_m).clamp(0.0, (n - 1) as f64);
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
        }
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
    }

    /// MJCF `<worldbody>` geoms of the terrain. Geoms get the terrain's collision class.
    pub fn write_geoms(&self, out: &mut String) {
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
        let _ = writeln!(
            out,
            "    <geom name=\"catch_floor\" class=\"terrain\" type=\"plane\" pos=\"0 0 {}\" size=\"200 200 0.1\"/>",
            floor - 0.01
        );
    }
}
