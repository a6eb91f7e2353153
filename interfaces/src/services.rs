//! Service names and QoS: the one place that maps every topic to its payload type.

use core::marker::PhantomData;

use crate::drivers::*;
use crate::faults::*;
use crate::gcs::*;
use crate::handover::*;
use crate::messages::*;
use crate::supervisor::*;
use crate::INTERFACE_VERSION;

/// Quality of service of one topic. Every process opens the topic through the runtime with
/// exactly these numbers. iceoryx2 lets the first process that opens a service create it with
/// the settings it asks for, and afterwards refuses an opener only if it asks for *more* than
/// the service offers (more publishers, subscribers or nodes, a larger buffer or history).
/// So a tool that creates a service with smaller settings (iceoryx2's defaults: 2 publishers,
/// 8 subscribers, a buffer of 2) locks the stack out of it: open services only through
/// `voliro_runtime::Bus`, which always asks for these.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Publishers at once: the active instance, a hot-swap's replacement in shadow, and a
    /// killed instance whose port is not yet cleaned up.
    pub max_publishers: usize,
    /// Subscribers at once: the stack's consumers plus tools (listener, top, recorder).
    pub max_subscribers: usize,
    /// Nodes that may open the service.
    pub max_nodes: usize,
    /// The largest receive buffer a subscriber may ask for. Control loops ask for a few
    /// samples; the recorder asks for many so that it can drain in batches.
    pub subscriber_max_buffer_size: usize,
    /// Samples a late subscriber receives on connecting. iceoryx2 keeps them in the
    /// publishing process and delivers them at its next send: a dead publisher delivers none.
    pub history_size: usize,
}

/// Streams that the control chain runs on.
pub const QOS_STREAM: Qos = Qos {
    max_publishers: 4,
    max_subscribers: 16,
    max_nodes: 32,
    subscriber_max_buffer_size: 4096,
    history_size: 1,
};

/// Low-rate status topics, with one publisher per process.
pub const QOS_STATUS: Qos = Qos {
    max_publishers: 24,
    max_subscribers: 16,
    max_nodes: 32,
    subscriber_max_buffer_size: 256,
    // A late subscriber (the simulator waiting for its peers) still learns each process's
    // last state.
    history_size: 1,
};

/// How the samples of a topic relate to the control cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// At most one sample per control cycle, with increasing `cycle_stamp_ns`, from whichever
    /// instance of its producer is active. A subscriber takes the first sample of each cycle
    /// and refuses a second one (two instances answering), an older one, and every sample of
    /// an instance that another instance has superseded.
    OnePerCycle,
    /// Any number per cycle, each publisher with its own sequence (mocap poses, health).
    Stream,
}

/// A typed topic: its name below the namespace, its payload type, its QoS.
#[derive(Debug)]
pub struct Topic<T> {
    pub name: &'static str,
    pub qos: Qos,
    pub delivery: Delivery,
    payload: PhantomData<fn() -> T>,
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Topic<T> {}

impl<T> Topic<T> {
    pub const fn new(name: &'static str, qos: Qos, delivery: Delivery) -> Self {
        Self {
            name,
            qos,
            delivery,
            payload: PhantomData,
        }
    }

    /// The full iceoryx2 service name, e.g. `voliro/v4/default/sensors/imu`. The namespace
    /// keeps two stacks on one machine (parallel tests) apart; the version keeps revisions
    /// apart.
    pub fn service_name(&self, namespace: &str) -> String {
        service_name(self.name, namespace)
    }
}

fn service_name(name: &str, namespace: &str) -> String {
    format!("voliro/v{INTERFACE_VERSION}/{namespace}/{name}")
}

/// The handover state of a swappable process (see [`crate::handover`]): one sample per cycle
/// from the active instance, read by its successor and by the supervisor, which keeps the
/// newest and hands it to a restarted instance. Nobody sleeps on it.
pub const QOS_STATE: Qos = Qos {
    // The active instance, a replacement, the supervisor handing a restart its state, and a
    // killed instance whose port is not yet cleaned up.
    max_publishers: 4,
    max_subscribers: 8,
    max_nodes: 32,
    subscriber_max_buffer_size: 4,
    history_size: 1,
};

pub const IMU: Topic<ImuSample> = Topic::new("sensors/imu", QOS_STREAM, Delivery::OnePerCycle);
pub const MOCAP: Topic<MocapPose> = Topic::new("sensors/mocap", QOS_STREAM, Delivery::Stream);
pub const STATE_ESTIMATE: Topic<StateEstimate> =
    Topic::new("estimation/state", QOS_STREAM, Delivery::OnePerCycle);
pub const POSE_SETPOINT: Topic<PoseSetpoint> =
    Topic::new("control/pose_setpoint", QOS_STREAM, Delivery::OnePerCycle);
pub const FORCE_SETPOINT: Topic<ForceSetpoint> =
    Topic::new("control/force_setpoint", QOS_STREAM, Delivery::OnePerCycle);
pub const WRENCH_SETPOINT: Topic<WrenchSetpoint> =
    Topic::new("control/wrench_setpoint", QOS_STREAM, Delivery::OnePerCycle);
pub const ACTUATOR_COMMAND: Topic<ActuatorCommand> =
    Topic::new("actuators/command", QOS_STREAM, Delivery::OnePerCycle);
pub const ACTUATOR_STATE: Topic<ActuatorState> =
    Topic::new("actuators/state", QOS_STREAM, Delivery::OnePerCycle);
pub const GROUND_TRUTH: Topic<GroundTruth> =
    Topic::new("sim/ground_truth", QOS_STREAM, Delivery::OnePerCycle);
pub const HEALTH: Topic<Health> = Topic::new("system/health", QOS_STATUS, Delivery::Stream);
pub const TILT_STATE: Topic<TiltState> =
    Topic::new("drivers/tilt_state", QOS_STREAM, Delivery::Stream);
pub const ESC_STATUS: Topic<EscStatus> =
    Topic::new("drivers/esc_status", QOS_STATUS, Delivery::Stream);
pub const HANDOVER: Topic<HandoverMessage> =
    Topic::new("system/handover", QOS_STATUS, Delivery::Stream);
pub const SUPERVISOR_REQUEST: Topic<SupervisorRequest> =
    Topic::new("system/supervisor/request", QOS_STATUS, Delivery::Stream);
pub const SUPERVISOR_EVENT: Topic<SupervisorEvent> =
    Topic::new("system/supervisor/event", QOS_STATUS, Delivery::Stream);
pub const STACK_STATUS: Topic<StackStatus> =
    Topic::new("system/stack_status", QOS_STATUS, Delivery::Stream);
pub const LOCKSTEP_CONTROL: Topic<LockstepControl> =
    Topic::new("sim/lockstep_control", QOS_STATUS, Delivery::Stream);
pub const FAULT_REQUEST: Topic<FaultRequest> =
    Topic::new("system/fault/request", QOS_STATUS, Delivery::Stream);
pub const FAULT_STATUS: Topic<FaultStatus> =
    Topic::new("system/fault/status", QOS_STATUS, Delivery::Stream);
pub const OFFBOARD_SETPOINT: Topic<OffboardSetpoint> =
    Topic::new("gcs/offboard_setpoint", QOS_STATUS, Delivery::Stream);
pub const GCS_COMMAND: Topic<GcsCommand> = Topic::new("gcs/command", QOS_STATUS, Delivery::Stream);
pub const COMMANDER_STATUS: Topic<CommanderStatus> =
    Topic::new("gcs/commander_status", QOS_STATUS, Delivery::Stream);

pub const POSITION_CONTROL_STATE: Topic<PositionControlState> =
    Topic::new("handover/position-control", QOS_STATE, Delivery::Stream);
pub const ATTITUDE_CONTROL_STATE: Topic<AttitudeControlState> =
    Topic::new("handover/attitude-control", QOS_STATE, Delivery::Stream);
pub const ALLOCATOR_STATE: Topic<AllocatorState> =
    Topic::new("handover/allocator", QOS_STATE, Delivery::Stream);
pub const COMMANDER_STATE: Topic<CommanderState> =
    Topic::new("handover/commander", QOS_STATE, Delivery::Stream);
pub const ESTIMATOR_STATE: Topic<EstimatorState> =
    Topic::new("handover/estimator", QOS_STATE, Delivery::Stream);

/// Every topic's name, for tools that list the graph.
pub const ALL_TOPIC_NAMES: [&str; 22] = [
    IMU.name,
    MOCAP.name,
    STATE_ESTIMATE.name,
    POSE_SETPOINT.name,
    FORCE_SETPOINT.name,
    WRENCH_SETPOINT.name,
    ACTUATOR_COMMAND.name,
    ACTUATOR_STATE.name,
    GROUND_TRUTH.name,
    HEALTH.name,
    TILT_STATE.name,
    ESC_STATUS.name,
    HANDOVER.name,
    SUPERVISOR_REQUEST.name,
    SUPERVISOR_EVENT.name,
    STACK_STATUS.name,
    LOCKSTEP_CONTROL.name,
    FAULT_REQUEST.name,
    FAULT_STATUS.name,
    OFFBOARD_SETPOINT.name,
    GCS_COMMAND.name,
    COMMANDER_STATUS.name,
];

/// The processes that hand their state over (hot-swap, restart), and their state topics.
pub const SWAPPABLE_PROCESSES: [(&str, &str); 5] = [
    ("position-control", POSITION_CONTROL_STATE.name),
    ("attitude-control", ATTITUDE_CONTROL_STATE.name),
    ("allocator", ALLOCATOR_STATE.name),
    ("commander", COMMANDER_STATE.name),
    ("estimator", ESTIMATOR_STATE.name),
];
