//! Scans as `sensor_msgs/PointCloud2` (a LiDAR driver's topic, or a bag's copy): the x, y, z
//! fields read by name, float32 or float64, little-endian. In a cloud that says it is not dense
//! (`is_dense` false, e.g. an organized cloud) a NaN point is a ray without a return and is
//! skipped; in a dense one it is a fault (the scan is refused by `LidarMemory::on_scan`).

use abot_msgs::sensor_msgs::msg::{PointCloud2, PointField};

/// Why a cloud could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CloudError {
    #[error("PointCloud2 has no float field `{0}`")]
    MissingField(&'static str),
    #[error("PointCloud2 is big-endian")]
    BigEndian,
    #[error("PointCloud2 layout: {0}")]
    Layout(String),
}

/// The cloud's points (x, y, z).
pub fn points_of(cloud: &PointCloud2) -> Result<Vec<[f32; 3]>, CloudError> {
    if cloud.is_bigendian {
        return Err(CloudError::BigEndian);
    }
    let step = cloud.point_step as usize;
    let n = cloud.width as usize * cloud.height as usize;
    let row = cloud.row_step as usize;
    let rows_fit = cloud.height as usize * row.max(cloud.width as usize * step) <= cloud.data.len();
    if step == 0 || !rows_fit || (cloud.height > 1 && row < cloud.width as usize * step) {
        return Err(CloudError::Layout(format!(
            "{} x {} points of {step} B (rows of {row} B) in {} B",
            cloud.width,
            cloud.height,
            cloud.data.len()
        )));
    }
    let field = |name: &'static str| -> Result<(usize, bool), CloudError> {
        let f = cloud.fields.iter().find(|f| f.name == name).ok_or(CloudError::MissingField(name))?;
        let wide = match f.datatype {
            PointField::FLOAT32 => false,
            PointField::FLOAT64 => true,
            _ => return Err(CloudError::MissingField(name)),
        };
        let size = if wide { 8 } else { 4 };
        if f.offset as usize + size > step {
            return Err(CloudError::Layout(format!("field `{name}` at {} beyond a {step} B point", f.offset)));
        }
        Ok((f.offset as usize, wide))
    };
    let axes = [field("x")?, field("y")?, field("z")?];
    let mut out = Vec::with_capacity(n);
    let rows = cloud.height.max(1) as usize;
    let row_bytes = if cloud.height > 1 { row } else { cloud.width as usize * step };
    for r in 0..rows {
        for c in 0..cloud.width as usize {
            let at = r * row_bytes + c * step;
            let read = |(offset, wide): (usize, bool)| -> f32 {
                let b = &cloud.data[at + offset..];
                if wide {
                    f64::from_le_bytes(b[..8].try_into().unwrap()) as f32
                } else {
                    f32::from_le_bytes(b[..4].try_into().unwrap())
                }
            };
            let p = [read(axes[0]), read(axes[1]), read(axes[2])];
            if !cloud.is_dense && p.iter().any(|v| v.is_nan()) {
                continue;
            }
            out.push(p);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(points: &[[f32; 4]], dense: bool) -> PointCloud2 {
        // x, y, z and an intensity, as a driver sends them.
        let field =
            |name: &str, offset| PointField { name: name.into(), offset, datatype: PointField::FLOAT32, count: 1 };
        PointCloud2 {
            height: 1,
            width: points.len() as u32,
            fields: vec![field("intensity", 12), field("x", 0), field("y", 4), field("z", 8)],
            point_step: 16,
            row_step: 16 * points.len() as u32,
            data: points.iter().flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes())).collect(),
            is_dense: dense,
            ..Default::default()
        }
    }

    #[test]
    fn fields_are_read_by_name_and_a_sparse_clouds_nan_points_skipped() {
        let pts = [[1.0, 2.0, 3.0, 9.0], [f32::NAN, f32::NAN, f32::NAN, 0.0], [4.0, 5.0, 6.0, 9.0]];
        assert_eq!(points_of(&cloud(&pts, false)).unwrap(), vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        // Dense: kept, for the memory to refuse the scan.
        assert_eq!(points_of(&cloud(&pts, true)).unwrap().len(), 3);
    }

    #[test]
    fn bad_clouds_are_named() {
        let mut c = cloud(&[[1.0, 2.0, 3.0, 0.0]], true);
        c.fields.retain(|f| f.name != "z");
        assert_eq!(points_of(&c), Err(CloudError::MissingField("z")));
        let mut c = cloud(&[[1.0, 2.0, 3.0, 0.0]], true);
        c.data.truncate(10);
        assert!(matches!(points_of(&c), Err(CloudError::Layout(_))));
        let mut c = cloud(&[[1.0, 2.0, 3.0, 0.0]], true);
        c.is_bigendian = true;
        assert_eq!(points_of(&c), Err(CloudError::BigEndian));
    }
}
