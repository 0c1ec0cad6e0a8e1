//! The straightforward memory, for the benchmark only (`abot bench lidar` prints it beside
//! [`crate::LidarMemory`]): every raw point of the last frames kept in the odometry frame, and on
//! each scan all of them moved into the current heading frame and binned through hash maps.

use std::collections::{HashMap, VecDeque};

use nalgebra::{Isometry3, Point3};

use crate::{heading_of, MemoryConfig};

pub struct NaiveMemory {
    cfg: MemoryConfig,
    lidar_in_base: Isometry3<f64>,
    frames: VecDeque<Vec<Point3<f64>>>,
}

impl NaiveMemory {
    pub fn new(cfg: MemoryConfig, lidar_in_base: Isometry3<f64>) -> NaiveMemory {
        NaiveMemory { cfg, lidar_in_base, frames: VecDeque::new() }
    }

    /// Takes a scan (LiDAR frame) at base pose `base`; returns the height map's cells as
    /// (i, j) -> highest point, m, in the heading frame.
    pub fn update(&mut self, base: &Isometry3<f64>, points: &[[f32; 3]]) -> HashMap<(i64, i64), f64> {
        let to_odom = base * self.lidar_in_base;
        let frame = points.iter().map(|p| to_odom * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect();
        self.frames.push_back(frame);
        while self.frames.len() > self.cfg.frames {
            self.frames.pop_front();
        }
        let to_heading = heading_of(base).inverse();
        let r = self.cfg.resolution_m;
        let mut voxels: HashMap<(i64, i64, i64), f64> = HashMap::new();
        for frame in &self.frames {
            for p in frame {
                let q = to_heading * p;
                let inside = (self.cfg.x_m[0]..self.cfg.x_m[1]).contains(&q.x)
                    && (self.cfg.y_m[0]..self.cfg.y_m[1]).contains(&q.y)
                    && (self.cfg.z_m[0]..self.cfg.z_m[1]).contains(&q.z);
                if inside {
                    let key = ((q.x / r).floor() as i64, (q.y / r).floor() as i64, (q.z / r).floor() as i64);
                    let top = voxels.entry(key).or_insert(q.z);
                    *top = top.max(q.z);
                }
            }
        }
        let mut cells: HashMap<(i64, i64), f64> = HashMap::new();
        for ((i, j, _), z) in voxels {
            let top = cells.entry((i, j)).or_insert(z);
            *top = top.max(z);
        }
        cells
    }
}
