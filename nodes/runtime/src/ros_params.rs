//! A node's parameters as ROS 2 tools see them: `ros2 param list/get/describe` through ros2-client's
//! parameter services (its spinner), with the values the node runs with. Our nodes read their
//! parameters once, at start, so `ros2 param set` is refused with the reason.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use ros2_client::{NodeOptions, ParameterValue};
use serde_yaml::Value;

/// The reason a `set` is refused once the node runs.
pub const READ_AT_START: &str = "read once at start: change it in the launch config and restart the node";

/// ROS 2 parameters from a node's parameters in force: a mapping becomes dotted names (as in a
/// ROS 2 params file), a list of one scalar type an array, anything else its YAML text.
pub fn ros_parameters(in_force: &BTreeMap<String, Value>) -> Vec<(String, ParameterValue)> {
    let mut out = Vec::new();
    for (name, value) in in_force {
        flatten(name, value, &mut out);
    }
    out
}

fn flatten(name: &str, value: &Value, out: &mut Vec<(String, ParameterValue)>) {
    if let Value::Mapping(map) = value {
        for (key, inner) in map {
            let key = match key {
                Value::String(s) => s.clone(),
                other => yaml_text(other),
            };
            flatten(&format!("{name}.{key}"), inner, out);
        }
        return;
    }
    out.push((name.to_string(), ros_value(value)));
}

fn ros_value(value: &Value) -> ParameterValue {
    match value {
        Value::Null => ParameterValue::NotSet,
        Value::Bool(b) => ParameterValue::Boolean(*b),
        Value::Number(n) => match n.as_i64() {
            Some(i) => ParameterValue::Integer(i),
            None => ParameterValue::Double(n.as_f64().unwrap_or(f64::NAN)),
        },
        Value::String(s) => ParameterValue::String(s.clone()),
        Value::Sequence(items) => array(items).unwrap_or_else(|| ParameterValue::String(yaml_text(value))),
        Value::Tagged(tagged) => ros_value(&tagged.value),
        Value::Mapping(_) => ParameterValue::String(yaml_text(value)),
    }
}

/// A list of one scalar type as the ROS 2 array of that type (integers among doubles: doubles).
fn array(items: &[Value]) -> Option<ParameterValue> {
    if items.is_empty() {
        return Some(ParameterValue::StringArray(Vec::new()));
    }
    if items.iter().all(Value::is_bool) {
        return Some(ParameterValue::BooleanArray(items.iter().filter_map(Value::as_bool).collect()));
    }
    if items.iter().all(Value::is_i64) {
        return Some(ParameterValue::IntegerArray(items.iter().filter_map(Value::as_i64).collect()));
    }
    if items.iter().all(Value::is_number) {
        return Some(ParameterValue::DoubleArray(items.iter().filter_map(Value::as_f64).collect()));
    }
    if items.iter().all(Value::is_string) {
        return Some(ParameterValue::StringArray(
            items.iter().filter_map(|v| v.as_str().map(str::to_string)).collect(),
        ));
    }
    None
}

fn yaml_text(value: &Value) -> String {
    serde_yaml::to_string(value).map(|s| s.trim_end().to_string()).unwrap_or_default()
}

/// Node options declaring `parameters` (and `use_sim_time`), whose values no one can change once
/// the node has started: ros2-client runs the validator on the declared values too, so it accepts
/// until `started` is set.
pub fn read_only_parameters(
    mut options: NodeOptions,
    parameters: Vec<(String, ParameterValue)>,
    use_sim_time: bool,
    started: Arc<AtomicBool>,
) -> NodeOptions {
    for (name, value) in parameters {
        options = options.declare_parameter(&name, value);
    }
    options.declare_parameter("use_sim_time", ParameterValue::Boolean(use_sim_time)).parameter_validator(Box::new(
        move |name: &str, _: &ParameterValue| {
            if started.load(Ordering::Relaxed) {
                Err(format!("`{name}` is {READ_AT_START}"))
            } else {
                Ok(())
            }
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn given(yaml: &str) -> BTreeMap<String, Value> {
        serde_yaml::from_str(yaml).unwrap()
    }

    #[test]
    fn scalars_lists_and_mappings_become_ros_parameters() {
        let params = ros_parameters(&given(
            "rate_hz: 50\nkp: 20.5\nname: walk\nstamped: true\nlimits: [0.5, 1]\nids: [1, 2]\n\
             skills: [stand, walk]\ngains: {kp: 40, kd: 1.5}\nmixed: [1, a]\nnone: null",
        ));
        let by_name: BTreeMap<_, _> = params.into_iter().collect();
        assert_eq!(by_name["rate_hz"], ParameterValue::Integer(50));
        assert_eq!(by_name["kp"], ParameterValue::Double(20.5));
        assert_eq!(by_name["name"], ParameterValue::String("walk".into()));
        assert_eq!(by_name["stamped"], ParameterValue::Boolean(true));
        assert_eq!(by_name["limits"], ParameterValue::DoubleArray(vec![0.5, 1.0]));
        assert_eq!(by_name["ids"], ParameterValue::IntegerArray(vec![1, 2]));
        assert_eq!(by_name["skills"], ParameterValue::StringArray(vec!["stand".into(), "walk".into()]));
        assert_eq!(by_name["gains.kp"], ParameterValue::Integer(40));
        assert_eq!(by_name["gains.kd"], ParameterValue::Double(1.5));
        assert_eq!(by_name["mixed"], ParameterValue::String("- 1\n- a".into()));
        assert_eq!(by_name["none"], ParameterValue::NotSet);
        assert!(!by_name.contains_key("gains"));
    }
}
