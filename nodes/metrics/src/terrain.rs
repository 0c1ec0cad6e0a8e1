//! Grading a height map (`abot_msgs/HeightMap` from `lidar_memory`) against the scene's true heights
//! (`/sim/terrain`, the same message type in the world frame).

use abot_msgs::abot_msgs::msg::HeightMap;
use lidar_memory::layout::{cell_centre, elevation_at, isometry};
use nalgebra::{Isometry3, Translation3};

/// The robot's footprint for "under the robot": half its length and width, m (base frame).
pub const FOOTPRINT_HALF_M: [f64; 2] = [0.35, 0.2];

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
