//! The layout of an `abot_msgs/HeightMap` (the memory's height map, and the sim's true terrain):
//! where a cell is, and the cell under a point. One source for the node, locomotion and grading.

use abot_msgs::abot_msgs::msg::HeightMap;
use abot_msgs::geometry_msgs::msg::{self as geometry, Pose};
use abot_msgs::time::to_ros_time;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};

pub fn isometry(p: &Pose) -> Isometry3<f64> {
    let o = &p.orientation;
    Isometry3::from_parts(
        Translation3::new(p.position.x, p.position.y, p.position.z),
        UnitQuaternion::from_quaternion(Quaternion::new(o.w, o.x, o.y, o.z)),
    )
}

/// The memory's height map as the message (`/lidar/height_map`): stamped with the newest scan's
/// capture time, in the odometry frame `frame`, its pose the map's centre and heading.
pub fn message(map: &crate::HeightMap, stamp_ns: i64, frame: &str, ego_motion: bool) -> HeightMap {
    let mut msg = HeightMap {
        resolution: map.resolution,
        size_x: map.nx as u32,
        size_y: map.ny as u32,
        elevation: map.elevation.clone(),
        confidence: map.confidence.clone(),
        age: map.age.clone(),
        frames: map.frames as u32,
        ego_motion,
        ..Default::default()
    };
    msg.header.stamp = to_ros_time(stamp_ns);
    msg.header.frame_id = frame.to_string();
    let half = Vector3::new(
        map.x0 as f64 + map.nx as f64 * map.resolution as f64 / 2.0,
        map.y0 as f64 + map.ny as f64 * map.resolution as f64 / 2.0,
        0.0,
    );
    let centre = map.heading * Point3::from(half);
    let q = map.heading.rotation;
    msg.pose = Pose {
        position: geometry::Point { x: centre.x, y: centre.y, z: centre.z },
        orientation: geometry::Quaternion { x: q.i, y: q.j, z: q.k, w: q.w },
    };
    msg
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

/// A height map a consumer can use: its layers the size of its grid, a positive resolution, a
/// finite pose.
pub fn check(map: &HeightMap) -> Result<(), String> {
    let cells = map.size_x as usize * map.size_y as usize;
    if cells == 0 || map.elevation.len() != cells {
        return Err(format!("{} elevations for {} x {} cells", map.elevation.len(), map.size_x, map.size_y));
    }
    if !(map.resolution.is_finite() && map.resolution > 0.0) {
        return Err(format!("resolution {}", map.resolution));
    }
    let (p, o) = (&map.pose.position, &map.pose.orientation);
    let values = [p.x, p.y, p.z, o.w, o.x, o.y, o.z];
    if values.iter().any(|v| !v.is_finite()) || (o.w * o.w + o.x * o.x + o.y * o.y + o.z * o.z) < 0.5 {
        return Err("a pose that is not finite".into());
    }
    if map.elevation.iter().any(|e| e.is_infinite()) {
        return Err("an infinite elevation".into());
    }
    Ok(())
}
