//! The node's parameter services (`rcl_interfaces`: get, get types, list, set, set atomically,
//! describe) and `/parameter_events`, served here instead of by ros2-client, whose store has no
//! descriptors: `describe_parameters` answers from the declared table ([`crate::ros::param_spec`])
//! with the description and unit, the numeric range and `read_only` for every parameter that
//! cannot change at run time. The `camera.pose.*` parameters always read the pose in effect,
//! whatever its source ([`ParamServer::mirror`]).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use futures::StreamExt as _;
use ros2_client::builtin_interfaces::Time;
use ros2_client::parameters::raw;
use ros2_client::rcl_interfaces as rcl;
use ros2_client::service::Server;
use ros2_client::{
    MessageTypeName, Name, Node, ParameterValue, Publisher, QosProfile, ServiceMapping,
    ServiceTypeName,
};
use tracing::warn;

use crate::ros::camera::lock;
use crate::ros::clock::NodeClock;
use crate::ros::param_spec::{self, ParamKind};

/// Decides whether a run-time set is taken (`Err` = refused with the reason).
pub(super) type Validator = Box<dyn Fn(&str, &ParameterValue) -> Result<(), String> + Send + Sync>;

/// The parameter values, their rules and the event publisher.
pub(super) struct ParamServer {
    values: Mutex<BTreeMap<String, ParameterValue>>,
    validator: Validator,
    events: Publisher<raw::ParameterEvent>,
    fqn: String,
    cameras: Vec<String>,
    clock: Arc<NodeClock>,
}

/// The six services' servers.
pub(super) struct Services {
    get: Server<rcl::GetParametersRequest, rcl::GetParametersResponse>,
    get_types: Server<rcl::GetParameterTypesRequest, rcl::GetParameterTypesResponse>,
    list: Server<rcl::ListParametersRequest, rcl::ListParametersResponse>,
    set: Server<rcl::SetParametersRequest, rcl::SetParametersResponse>,
    set_atomically: Server<rcl::SetParametersRequest, rcl::SetParametersAtomicallyResponse>,
    describe: Server<rcl::DescribeParametersRequest, rcl::DescribeParametersResponse>,
}

impl Services {
    /// Creates the services under the node's fully qualified name (`/ns/name/get_parameters`, …).
    ///
    /// # Errors
    /// A DDS failure, named.
    pub(super) fn create(node: &mut Node, fqn: &str) -> anyhow::Result<Self> {
        let qos = QosProfile::publisher_default();
        let name = |s: &str| {
            Name::new(fqn, s).map_err(|e| anyhow::anyhow!("service name {fqn}/{s}: {e:?}"))
        };
        macro_rules! server {
            ($srv:literal, $ty:literal) => {
                node.create_server(
                    ServiceMapping::Enhanced,
                    &name($srv)?,
                    &ServiceTypeName::new("rcl_interfaces", $ty),
                    qos.clone(),
                    qos.clone(),
                )
                .map_err(|e| anyhow::anyhow!("service {fqn}/{}: {e:?}", $srv))?
            };
        }
        Ok(Self {
            get: server!("get_parameters", "GetParameters"),
            get_types: server!("get_parameter_types", "GetParameterTypes"),
            list: server!("list_parameters", "ListParameters"),
            set: server!("set_parameters", "SetParameters"),
            set_atomically: server!("set_parameters_atomically", "SetParametersAtomically"),
            describe: server!("describe_parameters", "DescribeParameters"),
        })
    }
}

/// The `/parameter_events` writer (rclcpp's parameter-events QoS: reliable, keep last 1000).
///
/// # Errors
/// A DDS failure, named.
pub(super) fn events_publisher(node: &mut Node) -> anyhow::Result<Publisher<raw::ParameterEvent>> {
    let q = crate::ros::qos::qos(true, ros2_client::qos::Durability::Volatile, 1000);
    let name = Name::parse("/parameter_events")
        .map_err(|e| anyhow::anyhow!("topic /parameter_events: {e:?}"))?;
    let topic = node
        .create_topic(
            &name,
            MessageTypeName::new("rcl_interfaces", "ParameterEvent"),
            &q,
        )
        .map_err(|e| anyhow::anyhow!("topic /parameter_events: {e:?}"))?;
    node.create_publisher(&topic, Some(q))
        .map_err(|e| anyhow::anyhow!("publisher /parameter_events: {e:?}"))
}

/// `ParameterType` code of a value.
fn type_code(v: &ParameterValue) -> u8 {
    ParameterValue::to_parameter_type_raw(v)
}

/// The name of a `ParameterType` code.
fn type_name(code: u8) -> &'static str {
    match code {
        raw::ParameterType::BOOL => "bool",
        raw::ParameterType::INTEGER => "integer",
        raw::ParameterType::DOUBLE => "double",
        raw::ParameterType::STRING => "string",
        raw::ParameterType::BYTE_ARRAY => "byte array",
        raw::ParameterType::BOOL_ARRAY => "bool array",
        raw::ParameterType::INTEGER_ARRAY => "integer array",
        raw::ParameterType::DOUBLE_ARRAY => "double array",
        raw::ParameterType::STRING_ARRAY => "string array",
        _ => "unset value",
    }
}

/// `ParameterType` code of a declared kind.
fn kind_code(kind: ParamKind) -> u8 {
    match kind {
        ParamKind::Bool => raw::ParameterType::BOOL,
        ParamKind::Double => raw::ParameterType::DOUBLE,
        ParamKind::String => raw::ParameterType::STRING,
        ParamKind::StringArray => raw::ParameterType::STRING_ARRAY,
    }
}

impl ParamServer {
    /// A server holding `declared`, validating run-time sets with `validator`, publishing
    /// changes on `events` as `fqn`'s.
    pub(super) fn new(
        declared: BTreeMap<String, ParameterValue>,
        validator: Validator,
        events: Publisher<raw::ParameterEvent>,
        fqn: String,
        cameras: Vec<String>,
        clock: Arc<NodeClock>,
    ) -> Self {
        Self {
            values: Mutex::new(declared),
            validator,
            events,
            fqn,
            cameras,
            clock,
        }
    }

    /// The value of `name` (`NotSet` when undeclared).
    pub(super) fn get(&self, name: &str) -> ParameterValue {
        lock(&self.values)
            .get(name)
            .cloned()
            .unwrap_or(ParameterValue::NotSet)
    }

    fn publish(&self, new: Vec<raw::Parameter>, changed: Vec<raw::Parameter>) {
        if new.is_empty() && changed.is_empty() {
            return;
        }
        let event = raw::ParameterEvent {
            stamp: Time::from_nanos(self.clock.now_ns()),
            node: self.fqn.clone(),
            new_parameters: new,
            changed_parameters: changed,
            deleted_parameters: Vec::new(),
        };
        if let Err(e) = self.events.publish(event) {
            warn!("/parameter_events: {e:?}");
        }
    }

    /// Stores values the node itself holds (the pose in effect), bypassing the validator; a
    /// value that changed goes out on `/parameter_events`.
    pub(super) fn mirror(&self, values: &[(String, ParameterValue)]) {
        let mut changed = Vec::new();
        {
            let mut map = lock(&self.values);
            for (name, value) in values {
                if map.get(name) != Some(value) {
                    map.insert(name.clone(), value.clone());
                    changed.push(raw::Parameter {
                        name: name.clone(),
                        value: value.clone().into(),
                    });
                }
            }
        }
        self.publish(Vec::new(), changed);
    }

    /// Checks one set: declared, of the declared type (an integer is taken for a double, as
    /// `ros2 param set … 12` sends one), then the node's validator. The value to store.
    fn check(&self, name: &str, value: ParameterValue) -> Result<ParameterValue, String> {
        let Some(declared) = lock(&self.values).get(name).cloned() else {
            return Err(format!(
                "parameter {name} is not declared by this node (ros2 param list shows them)"
            ));
        };
        let declared_type = match (&declared, param_spec::lookup(name, &self.cameras)) {
            (ParameterValue::NotSet, Some((spec, _))) => kind_code(spec.kind),
            (v, _) => type_code(v),
        };
        let value = match value {
            ParameterValue::Integer(i) if declared_type == raw::ParameterType::DOUBLE => {
                ParameterValue::Double(i as f64)
            }
            v => v,
        };
        if declared_type != raw::ParameterType::NOT_SET && type_code(&value) != declared_type {
            return Err(format!(
                "wrong parameter type: {name} is a {}, not a {} (its type is fixed)",
                type_name(declared_type),
                type_name(type_code(&value))
            ));
        }
        (self.validator)(name, &value)?;
        Ok(value)
    }

    fn apply(&self, sets: Vec<(String, ParameterValue)>) {
        let mut changed = Vec::new();
        {
            let mut map = lock(&self.values);
            for (name, value) in sets {
                changed.push(raw::Parameter {
                    name: name.clone(),
                    value: value.clone().into(),
                });
                map.insert(name, value);
            }
        }
        self.publish(Vec::new(), changed);
    }

    /// `set_parameters`: each parameter on its own.
    pub(super) fn set(&self, params: Vec<raw::Parameter>) -> Vec<raw::SetParametersResult> {
        params
            .into_iter()
            .map(
                |p| match self.check(&p.name, ParameterValue::from(p.value)) {
                    Ok(value) => {
                        self.apply(vec![(p.name, value)]);
                        raw::SetParametersResult {
                            successful: true,
                            reason: String::new(),
                        }
                    }
                    Err(reason) => raw::SetParametersResult {
                        successful: false,
                        reason,
                    },
                },
            )
            .collect()
    }

    /// `set_parameters_atomically`: all or none. The pose of one camera is validated as one
    /// set by the validator per parameter, so a refused member refuses the whole set before any
    /// is stored; members already handed to a calibration store stay applied there (the store
    /// takes each pose set whole), as rclcpp's set action cannot roll back either.
    pub(super) fn set_atomically(&self, params: Vec<raw::Parameter>) -> raw::SetParametersResult {
        let mut sets = Vec::new();
        for p in params {
            match self.check(&p.name, ParameterValue::from(p.value)) {
                Ok(value) => sets.push((p.name, value)),
                Err(reason) => {
                    return raw::SetParametersResult {
                        successful: false,
                        reason,
                    };
                }
            }
        }
        self.apply(sets);
        raw::SetParametersResult {
            successful: true,
            reason: String::new(),
        }
    }

    /// `list_parameters`, with rclcpp's semantics: without prefixes the names with fewer than
    /// `depth` dots (0 = any); with prefixes the names equal to one or under `prefix.` within
    /// `depth` more levels. `prefixes` of the result are the listed names' namespaces.
    pub(super) fn list(&self, prefixes: &[String], depth: u64) -> rcl::ListParametersResult {
        let within = |s: &str| depth == 0 || (s.matches('.').count() as u64) < depth;
        let mut result = rcl::ListParametersResult {
            names: vec![],
            prefixes: vec![],
        };
        for name in lock(&self.values).keys() {
            let all = prefixes.is_empty() && within(name);
            let under = prefixes.iter().any(|prefix| {
                name == prefix
                    || name
                        .strip_prefix(prefix.as_str())
                        .and_then(|rest| rest.strip_prefix('.'))
                        .is_some_and(|rest| within(&format!(".{rest}")))
            });
            if all || under {
                result.names.push(name.clone());
                if let Some((ns, _)) = name.rsplit_once('.')
                    && !result.prefixes.iter().any(|p| p == ns)
                {
                    result.prefixes.push(ns.to_owned());
                }
            }
        }
        result
    }

    /// `describe_parameters`: the declared table's description, choices, range and whether
    /// the parameter may change at run time.
    pub(super) fn describe(&self, names: &[String]) -> Vec<raw::ParameterDescriptor> {
        names
            .iter()
            .map(|name| {
                let value = lock(&self.values).get(name).cloned();
                let spec = param_spec::lookup(name, &self.cameras).map(|(s, _)| s);
                let mut d = raw::ParameterDescriptor {
                    name: name.clone(),
                    r#type: raw::ParameterType::NOT_SET,
                    description: String::new(),
                    additional_constraints: String::new(),
                    read_only: true,
                    dynamic_typing: false,
                    floating_point_range: vec![],
                    integer_range: vec![],
                };
                match (value, spec) {
                    (Some(v), Some(s)) => {
                        d.r#type = match type_code(&v) {
                            raw::ParameterType::NOT_SET => kind_code(s.kind),
                            code => code,
                        };
                        d.description = s.description.to_owned();
                        d.read_only = !s.dynamic;
                        if !s.choices.is_empty() {
                            d.additional_constraints = format!("one of: {}", s.choices.join(", "));
                        }
                        if let Some((from_value, to_value)) = s.range {
                            d.floating_point_range = vec![raw::FloatingPointRange {
                                from_value,
                                to_value,
                                step: 0.0,
                            }];
                        }
                        if s.dynamic {
                            d.additional_constraints = "reads the pose in effect (parameters, TF \
                                                        or the calibration file); a set goes \
                                                        through the calibration checks"
                                .to_owned();
                        }
                    }
                    (Some(v), None) => {
                        d.r#type = type_code(&v);
                        d.description = "set at start".to_owned();
                    }
                    (None, _) => d.description = "not declared by this node".to_owned(),
                }
                d
            })
            .collect()
    }

    /// Serves the six services until the node goes away.
    pub(super) async fn serve(self: Arc<Self>, services: Services) {
        let Services {
            get,
            get_types,
            list,
            set,
            set_atomically,
            describe,
        } = services;
        let mut get_rq = get.receive_request_stream();
        let mut types_rq = get_types.receive_request_stream();
        let mut list_rq = list.receive_request_stream();
        let mut set_rq = set.receive_request_stream();
        let mut atomic_rq = set_atomically.receive_request_stream();
        let mut describe_rq = describe.receive_request_stream();
        loop {
            futures::select! {
                r = get_rq.select_next_some() => if let Ok((id, req)) = r {
                    let values = req.names.iter().map(|n| self.get(n).into()).collect();
                    let _ = get.async_send_response(id, rcl::GetParametersResponse { values }).await;
                },
                r = types_rq.select_next_some() => if let Ok((id, req)) = r {
                    let values = req.names.iter().map(|n| type_code(&self.get(n))).collect();
                    let _ = get_types
                        .async_send_response(id, rcl::GetParameterTypesResponse { values })
                        .await;
                },
                r = list_rq.select_next_some() => if let Ok((id, req)) = r {
                    let result = self.list(&req.prefixes, req.depth);
                    let _ = list.async_send_response(id, rcl::ListParametersResponse { result }).await;
                },
                r = set_rq.select_next_some() => if let Ok((id, req)) = r {
                    let results = self.set(req.parameter);
                    let _ = set.async_send_response(id, rcl::SetParametersResponse { results }).await;
                },
                r = atomic_rq.select_next_some() => if let Ok((id, req)) = r {
                    let result = self.set_atomically(req.parameter);
                    let _ = set_atomically
                        .async_send_response(id, rcl::SetParametersAtomicallyResponse { result })
                        .await;
                },
                r = describe_rq.select_next_some() => if let Ok((id, req)) = r {
                    let values = self.describe(&req.names);
                    let _ = describe
                        .async_send_response(id, rcl::DescribeParametersResponse { values })
                        .await;
                },
                complete => break,
            }
        }
    }
}
