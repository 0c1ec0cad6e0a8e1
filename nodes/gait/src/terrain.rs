//! The terrain under and ahead of the robot, from the LiDAR memory's height maps
//! (`/lidar/height_map`, in the odometry frame): heights at foot positions given in the robot's
//! level heading frame, whether a foothold is safe (not on an edge, a riser or a gap), how high a
//! swing has to pass to clear the ground under its path (parry3d), and how rough the ground ahead
//! is.
//!
//! The LiDAR never sees the ground under the body, and its 8-frame memory reaches back less than
//! a body length at walking speed: the rear feet step where the front feet were more than a
//! second before. So the runner keeps a [`TerrainMemory`] of its own: every seen cell of every
//! height map, in the odometry frame, the newest height winning, within a radius of the robot.

use std::collections::HashMap;

use abot_msgs::abot_msgs::msg::HeightMap;
use lidar_memory::layout::{cell_centre, isometry};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use parry3d::math::{Pose, Vec3};
use parry3d::query::{cast_shapes, ShapeCastOptions};
use parry3d::shape::{Capsule, Cuboid};

/// The ground the robot has seen, in the odometry frame: cells of `resolution` m (axis-aligned),
/// each the newest height a map gave it.
#[derive(Debug, Clone, Default)]
pub struct TerrainMemory {
    resolution: f64,
    cells: HashMap<(i64, i64), f32>,
}

/// Cells farther than this from the robot are forgotten, m.
pub const MEMORY_RADIUS_M: f64 = 3.0;

impl TerrainMemory {
    fn key(&self, x: f64, y: f64) -> (i64, i64) {
        ((x / self.resolution).floor() as i64, (y / self.resolution).floor() as i64)
    }

    /// Takes every seen cell of a height map (its resolution becomes the memory's), and forgets
    /// what is beyond `MEMORY_RADIUS_M` of `robot` (odometry x, y).
    pub fn update(&mut self, map: &HeightMap, robot: (f64, f64)) {
        let r = map.resolution as f64;
        if self.resolution != r {
            self.cells.clear();
            self.resolution = r;
        }
        let pose = isometry(&map.pose);
        for j in 0..map.size_y as usize {
            for i in 0..map.size_x as usize {
                let e = map.elevation[i + j * map.size_x as usize];
                if e.is_nan() {
                    continue;
                }
                let p = pose * cell_centre(map, i, j);
                let key = self.key(p.x, p.y);
                self.cells.insert(key, e);
            }
        }
        let (kx, ky) = self.key(robot.0, robot.1);
        let reach = (MEMORY_RADIUS_M / r).ceil() as i64;
        self.cells.retain(|(x, y), _| (x - kx).abs() <= reach && (y - ky).abs() <= reach);
    }

    /// The remembered ground height at odometry (x, y).
    pub fn height(&self, x: f64, y: f64) -> Option<f64> {
        if self.resolution <= 0.0 {
            return None;
        }
        self.cells.get(&self.key(x, y)).map(|&e| e as f64)
    }

    /// The seen cells whose squares meet the box `lo`..`hi` (odometry x, y): each cell's centre
    /// and height.
    pub fn cells_in(&self, lo: (f64, f64), hi: (f64, f64)) -> impl Iterator<Item = ((f64, f64), f64)> + '_ {
        let (k0, k1) = (self.key(lo.0, lo.1), self.key(hi.0, hi.1));
        let r = self.resolution;
        (k0.1..=k1.1).flat_map(move |j| (k0.0..=k1.0).map(move |i| (i, j))).filter_map(move |key| {
            let h = *self.cells.get(&key)?;
            Some((((key.0 as f64 + 0.5) * r, (key.1 as f64 + 0.5) * r), h as f64))
        })
    }

    pub fn len(&self) -> usize {
        self.cells.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }
}

/// How deep under its height the column a seen cell stands for reaches, m: deeper than any side
/// of it a swept foot could meet.
const COLUMN_DEPTH_M: f32 = 1.0;

/// A foothold this close to a height step is unsafe, m.
pub const EDGE_MARGIN_M: f64 = 0.06;
/// A height difference within the margin that makes an edge, m.
pub const EDGE_STEP_M: f64 = 0.03;

/// The remembered terrain seen from the base's current pose.
#[derive(Debug)]
pub struct TerrainView<'a> {
    map: &'a TerrainMemory,
    /// odom ← level heading frame of the base now.
    heading: Isometry3<f64>,
}

impl<'a> TerrainView<'a> {
    /// `position`, `orientation`: the base in the odometry frame (the estimate, as in `/odom`).
    pub fn new(map: &'a TerrainMemory, position: &Vector3<f64>, orientation: &UnitQuaternion<f64>) -> TerrainView<'a> {
        let (_, _, yaw) = orientation.euler_angles();
        let heading =
            Isometry3::from_parts((*position).into(), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw));
        TerrainView { map, heading }
    }

    /// A point of the heading frame (x, y) in the odometry frame.
    pub fn to_odom(&self, x: f64, y: f64) -> (f64, f64) {
        let p = self.heading * Point3::new(x, y, 0.0);
        (p.x, p.y)
    }

    /// A point of the odometry frame (x, y) in the heading frame.
    pub fn from_odom(&self, x: f64, y: f64) -> (f64, f64) {
        let p = self.heading.inverse_transform_point(&Point3::new(x, y, self.heading.translation.z));
        (p.x, p.y)
    }

    /// The base's height in the odometry frame.
    pub fn base_height(&self) -> f64 {
        self.heading.translation.z
    }

    /// Ground height (odometry z) under a point given in the level heading frame (x, y); None
    /// outside the map or unseen.
    pub fn height(&self, x: f64, y: f64) -> Option<f64> {
        let p = self.heading * Point3::new(x, y, 0.0);
        self.map.height(p.x, p.y)
    }

    /// A foothold is safe when the ground is seen there and all around it within the margin at
    /// one height (no edge, riser or gap under the foot).
    pub fn is_safe(&self, x: f64, y: f64) -> bool {
        let Some(centre) = self.height(x, y) else { return false };
        let m = EDGE_MARGIN_M;
        [(m, 0.0), (-m, 0.0), (0.0, m), (0.0, -m), (m, m), (m, -m), (-m, m), (-m, -m)]
            .iter()
            .all(|(dx, dy)| self.height(x + dx, y + dy).is_some_and(|h| (h - centre).abs() < EDGE_STEP_M))
    }

    /// The safe foothold nearest `(x, y)` within `radius` (2 cm candidates), or None. A sideways
    /// move counts three times its length: it narrows or widens the stance, which the roll of the
    /// trot does not like, while edges, risers and gaps mostly run across the way.
    pub fn nearest_safe(&self, x: f64, y: f64, radius: f64) -> Option<(f64, f64)> {
        if self.is_safe(x, y) {
            return Some((x, y));
        }
        let n = (radius / 0.02).round() as i32;
        let mut best: Option<(f64, (f64, f64))> = None;
        for i in -n..=n {
            // Along the way first; sideways only where nothing along it is safe.
            for j in [0].into_iter().chain((-n..=n).filter(|&j| j != 0)) {
                let (dx, dy) = (i as f64 * 0.02, j as f64 * 0.02);
                if (dx * dx + dy * dy).sqrt() > radius {
                    continue;
                }
                let d = (dx * dx + 9.0 * dy * dy).sqrt();
                if best.is_some_and(|(b, _)| b <= d) {
                    continue;
                }
                if self.is_safe(x + dx, y + dy) {
                    best = Some((d, (x + dx, y + dy)));
                }
            }
        }
        best.map(|(_, p)| p)
    }

    /// How high the centre of a foot of `radius` must be (odometry z) to move in a straight line
    /// from `a` to `b` (heading frame x, y) clear of the seen ground: the swept foot, a parry3d
    /// capsule, cast straight down onto each seen cell its shadow touches, a column cuboid up to
    /// the cell's height. The foot's round shape counts: a path that passes beside a higher cell
    /// within the radius rides lower over its edge than over its top. None if no seen cell is
    /// under it.
    pub fn clearance_along(&self, a: (f64, f64), b: (f64, f64), radius: f64) -> Option<f64> {
        let (a, b) = (self.to_odom(a.0, a.1), self.to_odom(b.0, b.1));
        let lo = (a.0.min(b.0) - radius, a.1.min(b.1) - radius);
        let hi = (a.0.max(b.0) + radius, a.1.max(b.1) + radius);
        let r = radius as f32;
        // In coordinates about `a` (f32).
        let foot = Capsule::new(Vec3::ZERO, Vec3::new((b.0 - a.0) as f32, (b.1 - a.1) as f32, 0.0), r);
        let half = self.map.resolution as f32 / 2.0;
        let column = Cuboid::new(Vec3::new(half, half, COLUMN_DEPTH_M / 2.0));
        let down = Vec3::new(0.0, 0.0, -1.0);
        let options = ShapeCastOptions::with_max_time_of_impact(f32::MAX);
        self.map
            .cells_in(lo, hi)
            .filter_map(|((x, y), h)| {
                // Each cast starts clear of its column (the foot 0.1 m over its top): the height
                // the foot comes down to over this cell.
                let start = h + radius + 0.1;
                let foot_at = Pose::translation(0.0, 0.0, start as f32);
                let at = Pose::translation((x - a.0) as f32, (y - a.1) as f32, h as f32 - COLUMN_DEPTH_M / 2.0);
                let hit = cast_shapes(&foot_at, down, &foot, &at, Vec3::ZERO, &column, options).ok()??;
                Some(start - hit.time_of_impact as f64)
            })
            .reduce(f64::max)
    }

    /// How uneven the ground ahead is: the spread (max − min) of the seen heights in the box
    /// `x` in [0, ahead], `|y|` <= half_width of the heading frame, m.
    pub fn roughness_ahead(&self, ahead: f64, half_width: f64) -> f64 {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let step = self.map.resolution;
        let mut x = 0.0;
        while x <= ahead {
            let mut y = -half_width;
            while y <= half_width {
                if let Some(h) = self.height(x, y) {
                    lo = lo.min(h);
                    hi = hi.max(h);
                }
                y += step;
            }
            x += step;
        }
        if hi >= lo {
            hi - lo
        } else {
            0.0
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A terrain memory of one height map of the given heights.
    pub(crate) fn memory_of(f: impl Fn(f64, f64) -> f64, centre: (f64, f64)) -> TerrainMemory {
        let mut m = TerrainMemory::default();
        m.update(&map_of(f, centre), centre);
        m
    }

    /// A height map in the odometry frame of the given heights (x fastest), centred on (cx, cy).
    pub(crate) fn map_of(f: impl Fn(f64, f64) -> f64, centre: (f64, f64)) -> HeightMap {
        let (nx, ny, r) = (80u32, 40u32, 0.05f32);
        let mut m = HeightMap { resolution: r, size_x: nx, size_y: ny, ..Default::default() };
        m.pose.position.x = centre.0;
        m.pose.position.y = centre.1;
        m.pose.orientation.w = 1.0;
        for j in 0..ny {
            for i in 0..nx {
                let x = centre.0 + (i as f64 + 0.5) * r as f64 - nx as f64 * r as f64 / 2.0;
                let y = centre.1 + (j as f64 + 0.5) * r as f64 - ny as f64 * r as f64 / 2.0;
                m.elevation.push(f(x, y) as f32);
            }
        }
        m
    }

    /// A step up of 0.15 m at world x = 0.5.
    pub(crate) fn step(x: f64, _: f64) -> f64 {
        if x >= 0.5 {
            0.15
        } else {
            0.0
        }
    }

    #[test]
    fn heights_edges_and_the_nearest_safe_foothold() {
        let map = memory_of(step, (1.0, 0.0));
        let view = TerrainView::new(&map, &Vector3::new(0.0, 0.0, 0.33), &UnitQuaternion::identity());
        assert_eq!(view.height(0.2, 0.0), Some(0.0));
        assert!((view.height(0.7, 0.0).unwrap() - 0.15).abs() < 1e-6);
        assert!(view.is_safe(0.3, 0.0) && view.is_safe(0.7, 0.0));
        assert!(!view.is_safe(0.51, 0.0), "on the edge");
        let (x, _) = view.nearest_safe(0.51, 0.0, 0.1).unwrap();
        assert!((x - 0.51).abs() >= 0.04 - 1e-9, "moved off the edge: {x}");
        // Across the step the foot's centre passes a radius over the tread; over flat ground a
        // radius over it; beside the step (2 cm out of a 2 cm foot's way) it does not meet it.
        let over = view.clearance_along((0.3, 0.0), (0.7, 0.0), 0.02).unwrap();
        assert!((over - 0.17).abs() < 1e-4, "{over}");
        let flat = view.clearance_along((0.0, 0.0), (0.4, 0.0), 0.02).unwrap();
        assert!((flat - 0.02).abs() < 1e-4, "{flat}");
        let before = view.clearance_along((0.0, 0.0), (0.5 - 0.021, 0.0), 0.02).unwrap();
        assert!((before - 0.02).abs() < 1e-4, "stops short of the riser: {before}");
        assert_eq!(view.clearance_along((5.0, 0.0), (5.3, 0.0), 0.02), None, "unseen ground");
        assert!((view.roughness_ahead(1.0, 0.2) - 0.15).abs() < 1e-6);
        // Turned around, the step is behind.
        let back = TerrainView::new(
            &map,
            &Vector3::new(0.0, 0.0, 0.33),
            &UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
        );
        assert_eq!(back.height(0.7, 0.0), Some(0.0), "world x = -0.7: before the step");
        assert_eq!(back.height(-0.7, 0.0).map(|h| (h - 0.15).abs() < 1e-6), Some(true));
    }

    #[test]
    fn a_round_foot_passing_an_edge_within_its_radius_rides_over_the_corner_not_the_top() {
        // A block 0.1 m high for world y >= 0.2 (cells of 5 cm: its edge at y = 0.2); the foot,
        // 3 cm in radius, swings along x with its centre 1 cm and then 4 cm beside the edge.
        let map = memory_of(|_, y| if y >= 0.2 { 0.1 } else { 0.0 }, (0.5, 0.0));
        let view = TerrainView::new(&map, &Vector3::new(0.0, 0.0, 0.33), &UnitQuaternion::identity());
        let r = 0.03;
        let near = view.clearance_along((0.3, 0.19), (0.6, 0.19), r).unwrap();
        let corner = 0.1 + (r * r - 0.01f64 * 0.01).sqrt();
        assert!((near - corner).abs() < 1e-3, "over the corner: {near} against {corner}");
        assert!(near < 0.1 + r - 1e-3, "lower than over the top");
        let clear = view.clearance_along((0.3, 0.16), (0.6, 0.16), r).unwrap();
        assert!((clear - r).abs() < 1e-4, "out of its way: on the floor {clear}");
        // Turned a quarter (heading +y): the same path in the heading frame runs across the block.
        let turned = TerrainView::new(
            &map,
            &Vector3::new(0.45, 0.0, 0.33),
            &UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        );
        let across = turned.clearance_along((0.0, 0.0), (0.3, 0.0), r).unwrap();
        assert!((across - (0.1 + r)).abs() < 1e-4, "onto the block: {across}");
    }

    /// The cost of one swing's clearance (docs/ARCHITECTURE.md): `cargo test --release -p
    /// abot-gait -- --ignored swing_clearance_cost --nocapture`.
    #[test]
    #[ignore = "a timing, run by hand in release"]
    fn swing_clearance_cost() {
        let map = memory_of(step, (1.0, 0.0));
        let view = TerrainView::new(&map, &Vector3::new(0.0, 0.0, 0.33), &UnitQuaternion::identity());
        let calls = 10_000;
        let started = std::time::Instant::now();
        for k in 0..calls {
            // A 0.3 m swing up the step (5 cm cells), its start moved a little each call.
            let over = view.clearance_along((0.3 + k as f64 * 1e-6, 0.1), (0.6, 0.12), 0.02).unwrap();
            assert!((over - 0.17).abs() < 1e-4, "{over}");
        }
        let us = started.elapsed().as_secs_f64() / calls as f64 * 1e6;
        println!("clearance along a 0.3 m swing over 5 cm cells: {us:.1} us a call");
    }
}
