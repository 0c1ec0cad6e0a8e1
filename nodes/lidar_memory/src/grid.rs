//! The voxel grid a scan is binned in, and the height map made from the memory's frames.

use nalgebra::{Isometry3, Point3};

use crate::MemoryConfig;

/// A voxel grid over the heading frame's box (`MemoryConfig::{x_m, y_m, z_m}`), x fastest: the
/// scratch space one scan is voxelized in. Voxels touched by the current scan are found by a
/// generation stamp, so a scan costs its points, not the grid's size.
#[derive(Debug, Clone)]
pub struct Grid {
    nx: usize,
    ny: usize,
    nz: usize,
    origin: [f32; 3],
    inv_res: f32,
    res: f32,
    generation: u32,
    mark: Vec<u32>,
    top: Vec<f32>,
    touched: Vec<u32>,
    /// Scratch: the scan's points in the heading frame.
    moved: Vec<[f32; 3]>,
}

/// An isometry as the rows of a 3 x 4 matrix (rotation, translation), f32.
fn affine(iso: &Isometry3<f64>) -> [f32; 12] {
    let m = iso.to_homogeneous().cast::<f32>();
    std::array::from_fn(|i| m[(i / 4, i % 4)])
}

#[inline]
fn apply(m: &[f32; 12], p: &[f32; 3]) -> [f32; 3] {
    std::array::from_fn(|r| m[4 * r] * p[0] + m[4 * r + 1] * p[1] + m[4 * r + 2] * p[2] + m[4 * r + 3])
}

fn cells(span: [f64; 2], res: f64) -> usize {
    ((span[1] - span[0]) / res).round() as usize
}

impl Grid {
    pub fn new(cfg: &MemoryConfig) -> Grid {
        let r = cfg.resolution_m;
        let (nx, ny, nz) = (cells(cfg.x_m, r), cells(cfg.y_m, r), cells(cfg.z_m, r));
        Grid {
            nx,
            ny,
            nz,
            origin: [cfg.x_m[0] as f32, cfg.y_m[0] as f32, cfg.z_m[0] as f32],
            inv_res: (1.0 / r) as f32,
            res: r as f32,
            generation: 0,
            mark: vec![0; nx * ny * nz],
            top: vec![0.0; nx * ny * nz],
            touched: Vec::new(),
            moved: Vec::new(),
        }
    }

    /// (nx, ny, nz).
    pub fn shape(&self) -> (usize, usize, usize) {
        (self.nx, self.ny, self.nz)
    }

    pub fn cells(&self) -> usize {
        self.nx * self.ny * self.nz
    }

    /// The voxel holding a point of the heading frame, x fastest; None outside the box.
    #[inline]
    pub fn index(&self, p: &[f32; 3]) -> Option<usize> {
        let ix = bin((p[0] - self.origin[0]) * self.inv_res, self.nx)?;
        let iy = bin((p[1] - self.origin[1]) * self.inv_res, self.ny)?;
        let iz = bin((p[2] - self.origin[2]) * self.inv_res, self.nz)?;
        Some(ix + self.nx * (iy + self.ny * iz))
    }

    /// Bins points (of the frame `to_heading` maps into the heading frame): afterwards the
    /// occupied voxels are those of these points alone. Returns how many fell inside the box.
    pub fn voxelize(&mut self, to_heading: &Isometry3<f64>, points: &[[f32; 3]]) -> usize {
        let m = affine(to_heading);
        let mut moved = std::mem::take(&mut self.moved);
        moved.clear();
        moved.extend(points.iter().map(|p| apply(&m, p)));
        let inside = self.bin_points(&moved);
        self.moved = moved;
        inside
    }

    /// As [`Grid::voxelize`] for points measured over a sweep (deskewing): `start`, `middle` and
    /// `end` map the LiDAR's frame at those instants of the sweep into the heading frame, and each
    /// point is moved by the transform at its own instant (`Lidar::sweep_fraction`), the quadratic
    /// through the three (the trunk's pitching within a sweep is curved; its error at a 2.5 Hz,
    /// 5° sway is about 0.15°).
    pub fn voxelize_swept(
        &mut self,
        start: &Isometry3<f64>,
        middle: &Isometry3<f64>,
        end: &Isometry3<f64>,
        points: &[[f32; 3]],
    ) -> usize {
        let [m0, m1, m2] = [start, middle, end].map(affine);
        // M(f) = M0 + f B + f² C through M(0) = M0, M(½) = M1, M(1) = M2.
        let b: [f32; 12] = std::array::from_fn(|i| -3.0 * m0[i] + 4.0 * m1[i] - m2[i]);
        let c: [f32; 12] = std::array::from_fn(|i| 2.0 * m0[i] - 4.0 * m1[i] + 2.0 * m2[i]);
        let mut moved = std::mem::take(&mut self.moved);
        moved.clear();
        // A pass without branches (vectorized), then the binning.
        moved.extend(points.iter().map(|p| {
            let f = abot_robot::profile::Lidar::sweep_fraction(*p);
            let (a, bp, cp) = (apply(&m0, p), apply(&b, p), apply(&c, p));
            std::array::from_fn(|r| a[r] + f * (bp[r] + f * cp[r]))
        }));
        let inside = self.bin_points(&moved);
        self.moved = moved;
        inside
    }

    /// Bins points already in the heading frame.
    fn bin_points(&mut self, points: &[[f32; 3]]) -> usize {
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            // Wrapped: clear the stamps once every 2^32 scans.
            self.mark.fill(0);
            self.generation = 1;
        }
        self.touched.clear();
        let mut inside = 0;
        for q in points {
            let Some(i) = self.index(q) else { continue };
            inside += 1;
            if self.mark[i] != self.generation {
                self.mark[i] = self.generation;
                self.top[i] = q[2];
                self.touched.push(i as u32);
            } else if q[2] > self.top[i] {
                self.top[i] = q[2];
            }
        }
        inside
    }

    /// The occupied voxels of the last `voxelize`: each its centre's x and y and its highest
    /// point's z, in the heading frame.
    pub fn occupied_voxels(&self) -> Vec<[f32; 3]> {
        self.touched
            .iter()
            .map(|&i| {
                let i = i as usize;
                let (ix, iy) = (i % self.nx, (i / self.nx) % self.ny);
                [
                    self.origin[0] + (ix as f32 + 0.5) * self.res,
                    self.origin[1] + (iy as f32 + 0.5) * self.res,
                    self.top[i],
                ]
            })
            .collect()
    }
}

/// A 2.5-D height map in a heading frame: `nx` x `ny` cells of `resolution` m, cell (i, j) at
/// index i + j * nx, its centre at (x0 + (i + ½) r, y0 + (j + ½) r) in the heading frame.
#[derive(Debug, Clone, PartialEq)]
pub struct HeightMap {
    pub resolution: f32,
    pub nx: usize,
    pub ny: usize,
    /// The heading-frame coordinates of the map's (-x, -y) corner.
    pub x0: f32,
    pub y0: f32,
    /// The heading frame, in the odometry frame.
    pub heading: Isometry3<f64>,
    /// Height of the highest surface in the cell, m, z of the odometry frame; NaN where unseen.
    pub elevation: Vec<f32>,
    /// The share of the memory's frames that saw the cell, [0, 1].
    pub confidence: Vec<f32>,
    /// Age of the newest frame that saw the cell, s; NaN where unseen.
    pub age: Vec<f32>,
    /// Frames it was made from.
    pub frames: usize,
    frame_mark: Vec<u32>,
    frame_top: Vec<f32>,
    frame_cells: Vec<u32>,
    seen: Vec<u16>,
    generation: u32,
}

impl HeightMap {
    pub(crate) fn new(cfg: &MemoryConfig, heading: Isometry3<f64>) -> HeightMap {
        let r = cfg.resolution_m;
        let (nx, ny) = (cells(cfg.x_m, r), cells(cfg.y_m, r));
        let n = nx * ny;
        HeightMap {
            resolution: r as f32,
            nx,
            ny,
            x0: cfg.x_m[0] as f32,
            y0: cfg.y_m[0] as f32,
            heading,
            elevation: vec![f32::NAN; n],
            confidence: vec![0.0; n],
            age: vec![f32::NAN; n],
            frames: 0,
            frame_mark: vec![0; n],
            frame_top: vec![0.0; n],
            frame_cells: Vec::new(),
            seen: vec![0; n],
            generation: 0,
        }
    }

    /// The cell holding a heading-frame point (x, y); None outside the map.
    #[inline]
    pub fn cell(&self, x: f32, y: f32) -> Option<usize> {
        let i = bin((x - self.x0) / self.resolution, self.nx)?;
        let j = bin((y - self.y0) / self.resolution, self.ny)?;
        Some(i + j * self.nx)
    }

    /// Adds one frame's voxels (heading frame), frames taken newest first: a cell keeps the first
    /// frame's height that saw it.
    pub(crate) fn add_frame(&mut self, voxels: &[[f32; 3]], age_s: f64) {
        self.generation += 1;
        self.frame_cells.clear();
        for v in voxels {
            let Some(c) = self.cell(v[0], v[1]) else { continue };
            if self.frame_mark[c] != self.generation {
                self.frame_mark[c] = self.generation;
                self.frame_top[c] = v[2];
                self.frame_cells.push(c as u32);
            } else if v[2] > self.frame_top[c] {
                self.frame_top[c] = v[2];
            }
        }
        for &c in &self.frame_cells {
            let c = c as usize;
            self.seen[c] += 1;
            if self.elevation[c].is_nan() {
                self.elevation[c] = self.frame_top[c];
                self.age[c] = age_s as f32;
            }
        }
    }

    /// Heading-frame heights to the odometry frame, and the confidence of each cell.
    pub(crate) fn finish(&mut self, base_z: f32) {
        self.frames = self.generation as usize;
        let frames = self.generation.max(1) as f32;
        for c in 0..self.elevation.len() {
            self.elevation[c] += base_z;
            self.confidence[c] = self.seen[c] as f32 / frames;
        }
    }

    /// The elevation (odometry frame) under a heading-frame point; None outside or unseen.
    pub fn elevation_at(&self, x: f32, y: f32) -> Option<f32> {
        self.cell(x, y).map(|c| self.elevation[c]).filter(|e| !e.is_nan())
    }

    /// Cells seen by at least one frame.
    pub fn seen_cells(&self) -> usize {
        self.elevation.iter().filter(|e| !e.is_nan()).count()
    }

    /// The heading-frame centre of cell (i, j).
    pub fn centre(&self, i: usize, j: usize) -> Point3<f32> {
        Point3::new(self.x0 + (i as f32 + 0.5) * self.resolution, self.y0 + (j as f32 + 0.5) * self.resolution, 0.0)
    }
}

/// The bin of a coordinate in cells along an axis of `n` bins; None before the first, past the
/// last, or NaN (which fails the comparison, so `as usize` never sees it or a negative value).
#[inline]
fn bin(cells: f32, n: usize) -> Option<usize> {
    (cells >= 0.0).then_some(cells as usize).filter(|&i| i < n)
}
