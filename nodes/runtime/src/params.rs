//! Node parameters: declared with defaults by the node, supplied by the launch config, validated at
//! start. An unknown or ill-typed parameter stops the node with a message naming it.

use std::collections::BTreeMap;
use std::time::Duration;

use abot_robot::tf::Frames;
use abot_robot::RobotModel;

use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_yaml::Value;

use crate::RuntimeError;

/// The parameters given to one node, consumed by declarations.
#[derive(Debug, Clone)]
pub struct Parameters {
    node: String,
    given: BTreeMap<String, Value>,
    declared: Vec<String>,
    /// Each declared parameter's value in force: the given one, else the default.
    in_force: BTreeMap<String, Value>,
    frames: Frames,
}

impl Parameters {
    /// `values` is the node's `params:` mapping from the launch config (or null for none).
    pub fn new(node: &str, values: &Value) -> Result<Self, RuntimeError> {
        let mut given = BTreeMap::new();
        match values {
            Value::Null => {}
            Value::Mapping(map) => {
                for (key, value) in map {
                    let Value::String(key) = key else {
                        return Err(RuntimeError::Parameter(format!("{node}: parameter name {key:?} is not a string")));
                    };
                    given.insert(key.clone(), value.clone());
                }
            }
            other => {
                return Err(RuntimeError::Parameter(format!("{node}: `params` must be a mapping, got {other:?}")));
            }
        }
        Ok(Parameters {
            node: node.to_string(),
            given,
            declared: Vec::new(),
            in_force: BTreeMap::new(),
            frames: Frames::default(),
        })
    }

    /// With the graph's frame names (the params file's `frames`).
    pub fn with_frames(mut self, frames: Frames) -> Self {
        self.frames = frames;
        self
    }

    /// The graph's frame names (the launch config's `frames`, REP 105's by default).
    pub fn frames(&self) -> &Frames {
        &self.frames
    }

    /// Declares `name` with a default; returns the given value or the default.
    pub fn get<T: DeserializeOwned + Serialize>(&mut self, name: &str, default: T) -> Result<T, RuntimeError> {
        match self.get_optional(name)? {
            Some(value) => Ok(value),
            None => {
                if let Ok(value) = serde_yaml::to_value(&default) {
                    self.in_force.insert(name.to_string(), value);
                }
                Ok(default)
            }
        }
    }

    /// The declared parameters and the value each is run with (the given one, else its default),
    /// by name: what the node offers to `ros2 param list/get`.
    pub fn in_force(&self) -> &BTreeMap<String, Value> {
        &self.in_force
    }

    /// Declares `name`, which must be given.
    pub fn require<T: DeserializeOwned>(&mut self, name: &str) -> Result<T, RuntimeError> {
        self.get_optional(name)?
            .ok_or_else(|| RuntimeError::Parameter(format!("{}: required parameter `{name}` is missing", self.node)))
    }

    /// Declares a number that must lie in `[min, max]`.
    pub fn get_in_range(&mut self, name: &str, default: f64, min: f64, max: f64) -> Result<f64, RuntimeError> {
        let value: f64 = self.get(name, default)?;
        if !(min..=max).contains(&value) {
            return Err(RuntimeError::Parameter(format!(
                "{}: parameter `{name}` = {value} is outside [{min}, {max}]",
                self.node
            )));
        }
        Ok(value)
    }

    /// Declares a duration given in milliseconds, which must lie in `[min_ms, max_ms]`.
    pub fn millis(&mut self, name: &str, default_ms: f64, min_ms: f64, max_ms: f64) -> Result<Duration, RuntimeError> {
        Ok(Duration::from_secs_f64(self.get_in_range(name, default_ms, min_ms, max_ms)? / 1e3))
    }

    /// Declares `urdf` (default `urdf/tutu.urdf`) and loads the robot: the URDF and its profile.
    pub fn robot(&mut self) -> Result<RobotModel, RuntimeError> {
        let urdf: String = self.get("urdf", "urdf/tutu.urdf".to_string())?;
        RobotModel::from_urdf_file(&urdf).map_err(|e| RuntimeError::Config(format!("loading {urdf}: {e}")))
    }

    fn get_optional<T: DeserializeOwned>(&mut self, name: &str) -> Result<Option<T>, RuntimeError> {
        if self.declared.iter().any(|d| d == name) {
            return Err(RuntimeError::Parameter(format!("{}: parameter `{name}` declared twice", self.node)));
        }
        self.declared.push(name.to_string());
        let Some(value) = self.given.get(name) else {
            return Ok(None);
        };
        self.in_force.insert(name.to_string(), value.clone());
        serde_yaml::from_value(value.clone()).map(Some).map_err(|e| {
            RuntimeError::Parameter(format!(
                "{}: parameter `{name}` has the wrong type ({}): {e}",
                self.node,
                describe(value)
            ))
        })
    }

    /// Ends declaration: any given parameter that was never declared is an error.
    pub fn finish(self) -> Result<(), RuntimeError> {
        let unknown: Vec<&String> = self.given.keys().filter(|k| !self.declared.contains(k)).collect();
        if unknown.is_empty() {
            return Ok(());
        }
        let names: Vec<String> = unknown.iter().map(|k| format!("`{k}`")).collect();
        Err(RuntimeError::Parameter(format!(
            "{}: unknown parameter{} {} (declared: {})",
            self.node,
            if unknown.len() > 1 { "s" } else { "" },
            names.join(", "),
            self.declared.join(", ")
        )))
    }
}

fn describe(value: &Value) -> String {
    match value {
        Value::Null => "null".into(),
        Value::Bool(b) => format!("bool {b}"),
        Value::Number(n) => format!("number {n}"),
        Value::String(s) => format!("string {s:?}"),
        Value::Sequence(s) => format!("list of {}", s.len()),
        Value::Mapping(_) => "mapping".into(),
        Value::Tagged(_) => "tagged value".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(yaml: &str) -> Parameters {
        Parameters::new("test_node", &serde_yaml::from_str(yaml).unwrap()).unwrap()
    }

    #[test]
    fn given_values_override_defaults_and_missing_ones_default() {
        let mut p = params("rate_hz: 100.0\nname: x");
        assert_eq!(p.get("rate_hz", 200.0).unwrap(), 100.0);
        assert_eq!(p.get("name", String::new()).unwrap(), "x");
        assert_eq!(p.get("timeout_ms", 50u32).unwrap(), 50);
        p.finish().unwrap();
    }

    #[test]
    fn unknown_parameter_is_named() {
        let mut p = params("rate_hz: 100.0\nrat_hz: 5");
        p.get("rate_hz", 200.0).unwrap();
        let err = p.finish().unwrap_err().to_string();
        assert!(err.contains("test_node") && err.contains("`rat_hz`"), "{err}");
    }

    #[test]
    fn ill_typed_parameter_is_named() {
        let mut p = params("rate_hz: fast");
        let err = p.get("rate_hz", 200.0).unwrap_err().to_string();
        assert!(err.contains("`rate_hz`") && err.contains("\"fast\""), "{err}");
    }

    #[test]
    fn out_of_range_and_missing_required_are_named() {
        let mut p = params("rate_hz: 5000");
        let err = p.get_in_range("rate_hz", 200.0, 1.0, 1000.0).unwrap_err().to_string();
        assert!(err.contains("`rate_hz`") && err.contains("5000"), "{err}");
        let err = p.require::<Vec<String>>("joint_order").unwrap_err().to_string();
        assert!(err.contains("`joint_order`") && err.contains("missing"), "{err}");
    }

    #[test]
    fn params_must_be_a_mapping() {
        let err = Parameters::new("n", &serde_yaml::from_str("[1, 2]").unwrap()).unwrap_err().to_string();
        assert!(err.contains("mapping"), "{err}");
    }
}
