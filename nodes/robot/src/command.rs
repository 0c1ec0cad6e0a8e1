//! Joint targets sent by another node, by joint name: checked against the robot (every joint once,
//! finite values, gains inside the profile's limits) and put in the model's joint order. The one
//! input check of the arbiter (runner targets) and the bridge (arbiter commands).

use crate::RobotModel;

/// Per-joint targets in the model's joint order.
#[derive(Debug, Clone, PartialEq)]
pub struct JointCommand {
    pub q: Vec<f64>,
    pub dq: Vec<f64>,
    pub kp: Vec<f64>,
    pub kd: Vec<f64>,
    pub tau_ff: Vec<f64>,
}

/// Targets as sent: joint names and one value per name in each field.
#[derive(Debug, Clone, Copy)]
pub struct NamedTargets<'a> {
    pub joint_names: &'a [String],
    pub q: &'a [f64],
    pub dq: &'a [f64],
    pub kp: &'a [f64],
    pub kd: &'a [f64],
    pub tau_ff: &'a [f64],
}

impl RobotModel {
    /// Checks `t` and maps it into this model's joint order; the error says what is wrong.
    pub fn joint_command(&self, t: NamedTargets) -> Result<JointCommand, String> {
        let n = t.joint_names.len();
        let fields = [("q", t.q), ("dq", t.dq), ("kp", t.kp), ("kd", t.kd), ("tau_ff", t.tau_ff)];
        for (field, values) in fields {
            if values.len() != n {
                return Err(format!("{field} has {} values for {n} joint names", values.len()));
            }
        }
        let max = self.profile().gains.max;
        let mut slot = vec![None; self.num_joints()];
        for (k, name) in t.joint_names.iter().enumerate() {
            let j = self.joint_index(name).map_err(|_| format!("unknown joint `{name}`"))?;
            if slot[j].replace(k).is_some() {
                return Err(format!("joint `{name}` given twice"));
            }
            if let Some((field, v)) = fields.iter().map(|(f, v)| (f, v[k])).find(|(_, v)| !v.is_finite()) {
                return Err(format!("non-finite {field} ({v}) for `{name}`"));
            }
            if !(0.0..=max.kp).contains(&t.kp[k]) || !(0.0..=max.kd).contains(&t.kd[k]) {
                return Err(format!(
                    "gains outside kp [0, {}], kd [0, {}]: `{name}` has kp {}, kd {}",
                    max.kp, max.kd, t.kp[k], t.kd[k]
                ));
            }
        }
        let order: Vec<usize> = slot
            .iter()
            .enumerate()
            .map(|(j, k)| k.ok_or_else(|| format!("joint `{}` missing", self.joint_names()[j])))
            .collect::<Result<_, _>>()?;
        let pick = |values: &[f64]| order.iter().map(|&k| values[k]).collect();
        Ok(JointCommand { q: pick(t.q), dq: pick(t.dq), kp: pick(t.kp), kd: pick(t.kd), tau_ff: pick(t.tau_ff) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_by_name_are_reordered_and_every_fault_is_named() {
        let model = RobotModel::tutu();
        let names: Vec<String> = model.motor_order().to_vec();
        let q: Vec<f64> = (0..12).map(|k| k as f64 * 0.01).collect();
        let (zeros, kp, kd) = (vec![0.0; 12], vec![40.0; 12], vec![1.0; 12]);
        let t = NamedTargets { joint_names: &names, q: &q, dq: &zeros, kp: &kp, kd: &kd, tau_ff: &zeros };
        let c = model.joint_command(t).unwrap();
        for (k, name) in names.iter().enumerate() {
            assert_eq!(c.q[model.joint_index(name).unwrap()], q[k]);
        }
        let mut twice = names.clone();
        twice[1] = twice[0].clone();
        assert!(model.joint_command(NamedTargets { joint_names: &twice, ..t }).unwrap_err().contains("given twice"));
        let mut unknown = names.clone();
        unknown[0] = "FR_knee_joint".into();
        assert!(model
            .joint_command(NamedTargets { joint_names: &unknown, ..t })
            .unwrap_err()
            .contains("FR_knee_joint"));
        let nan: Vec<f64> = q.iter().map(|v| if *v > 0.05 { f64::NAN } else { *v }).collect();
        assert!(model.joint_command(NamedTargets { q: &nan, ..t }).unwrap_err().contains("non-finite q"));
        let hot = vec![500.0; 12];
        assert!(model.joint_command(NamedTargets { kp: &hot, ..t }).unwrap_err().contains("outside kp [0, 200]"));
        assert!(model.joint_command(NamedTargets { q: &q[..11], ..t }).unwrap_err().contains("11 values"));
    }
}
