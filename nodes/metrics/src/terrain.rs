//! Grading a height map (`abot_msgs/HeightMap` from `lidar_memory`) against the scene's true heights
//! (`/sim/terrain`, the same message type in the world frame).

use abot_msgs::abot_msgs::msg::HeightMap;
use abot_msgs::geometry_msgs::msg::Pose;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};

/// The robot's footprint for "under the robot": half its length and width, m (base frame).
pub const FOOTPRINT_HALF_M: [f64; 2] = [0.35, 0.2];

pub fn isometry(p: &Pose) -> Isometry3<f64> {
    let o = &p.orientation;
    Isometry3::from_parts(
        Translation3::new(p.position.x, p.position.y, p.position.z),
        UnitQuaternion::from_quaternion(Quaternion::new(o.w, o.x, o.y, o.z)),
    )
}

/// The centre of cell (i, j) in the map's own frame (the message's layout).
pub fn cell_centre(map: &HeightMap, i: usize, j: usize) -> Point3<f64> {
    let r = map.resolution as f64;
    Point3::new(
        (i as f64 + 0.5) * r - map.size_x as f64 * r / 2.0,
        (j as f64 + 0.5) * r - map.size_y as f64 * r / 2.0,
        0.0,
    )
}

/// The elevation of the map's cell holding (x, y) of its own frame's parent (`header.frame_id`);
/// None outside or unseen.
pub fn elevation_at(map: &HeightMap, x: f64, y: f64) -> Option<f64> {
    let local = isometry(&map.pose).inverse_transform_point(&Point3::new(x, y, 0.0));
    let r = map.resolution as f64;
    let i = (local.x / r + map.size_x as f64 / 2.0).floor();
    let j = (local.y / r + map.size_y as f64 / 2.0).floor();
    if i < 0.0 || j < 0.0 || i >= map.size_x as f64 || j >= map.size_y as f64 {
        return None;
    }
    let v = map.elevation[i as usize + j as usize * map.size_x as usize];
    (!v.is_nan()).then_some(v as f64)
}

/// Height errors of a map's seen cells, m: every one, and those under the robot's footprint.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MapErrors {
    pub all: Vec<f64>,
    pub under: Vec<f64>,
}

/// Each seen cell of `map` put into the world through the odometry pose (`odom_base`, the map's
/// frame) and the true pose (`true_base`) of the base at the map's stamp, against the true height.
pub fn height_map_errors(
    map: &HeightMap,
    terrain: &HeightMap,
    odom_base: &Isometry3<f64>,
    true_base: &Isometry3<f64>,
) -> MapErrors {
    let world_from_odom = true_base * odom_base.inverse();
    let map_pose = isometry(&map.pose);
    let mut out = MapErrors::default();
    for j in 0..map.size_y as usize {
        for i in 0..map.size_x as usize {
            let e = map.elevation[i + j * map.size_x as usize];
            if e.is_nan() {
                continue;
            }
            let mut p = map_pose * cell_centre(map, i, j);
            p.z = e as f64;
            let w = world_from_odom * p;
            let Some(h) = elevation_at(terrain, w.x, w.y) else { continue };
            let err = (w.z - h).abs();
            out.all.push(err);
            let b = true_base.inverse_transform_point(&w);
            if b.x.abs() < FOOTPRINT_HALF_M[0] && b.y.abs() < FOOTPRINT_HALF_M[1] {
                out.under.push(err);
            }
        }
    }
    out
}

/// The pose at time `t` of a time-ordered pose series (ns), interpolated between its neighbours;
/// None outside the series or across a gap longer than `max_gap`.
pub fn pose_at(series: &[(i64, Isometry3<f64>)], t: i64, max_gap: i64) -> Option<Isometry3<f64>> {
    let i = series.partition_point(|(s, _)| *s < t);
    if i < series.len() && series[i].0 == t {
        return Some(series[i].1);
    }
    if i == 0 || i >= series.len() {
        return None;
    }
    let ((ta, a), (tb, b)) = (series[i - 1], series[i]);
    if tb - ta > max_gap {
        return None;
    }
    let s = (t - ta) as f64 / (tb - ta) as f64;
    let translation = a.translation.vector.lerp(&b.translation.vector, s);
    Some(Isometry3::from_parts(Translation3::from(translation), a.rotation.slerp(&b.rotation, s)))
}
