//! The bridge's two ends on the local iceoryx2 domain, typed by the service they carry:
//! an [`Outgoing`] reads a service's samples as bytes (the published layout, unchanged),
//! an [`Incoming`] republishes bytes that came from another host as a sample of its
//! type, waking the subscribers (`.ready`), after checking that the far side's layout is
//! its own.

use float_shared::rig::transport::{type_name, Payload, Pub, RigNode, Sub};
use float_shared::wire::{self, services, Stamped};

/// A wire payload the bridge carries: plain bytes ([`bytemuck::Pod`]), with the time it
/// was published (the order the bridge keeps across services).
pub trait Wire: Payload + bytemuck::Pod {
    /// When the sample was published (ns, monotonic).
    fn sent_ns(&self) -> u64;
}

macro_rules! stamped_wire {
    ($($t:ty),*) => {$(
        impl Wire for $t {
            fn sent_ns(&self) -> u64 {
                self.stamp().sent_ns
            }
        }
    )*};
}

stamped_wire!(
    wire::PsdFrame,
    wire::EncoderFrame,
    wire::ValveCommand,
    wire::ServoCommand,
    wire::Bulbs,
    wire::Estimate,
    wire::SupervisorCommand,
    wire::SupervisorStatus,
    wire::Health,
    wire::Membership,
    wire::Truth,
    wire::PlantTick,
    wire::PlantEventMsg,
    wire::StepLog,
    wire::RecorderProgress
);

impl Wire for wire::TickRecord {
    fn sent_ns(&self) -> u64 {
        self.sent_ns
    }
}

/// The layout a sample of `T` is sent with and checked against: its versioned type name
/// and size (`float::ValveCommand::v1/64`).
pub fn layout<T: Wire>() -> String {
    format!("{}/{}", type_name::<T>(), std::mem::size_of::<T>())
}

/// Calls `$f::<T>($args)` with `T` the payload type of the rig's service `$service`,
/// giving `Some(result)`, or `None` for a name that is no service of the rig.
macro_rules! with_payload {
    ($service:expr, $f:ident($($a:expr),*)) => {{
        use float_shared::wire::*;
        let s: &str = $service;
        if s.starts_with("float/") && s.ends_with("/health") {
            Some($f::<Health>($($a),*))
        } else if s.starts_with("float/") && s.ends_with("/timing") {
            Some($f::<TickRecord>($($a),*))
        } else {
            match s {
                services::HW_PSD => Some($f::<PsdFrame>($($a),*)),
                services::HW_ENCODERS => Some($f::<EncoderFrame>($($a),*)),
                services::HW_VALVES => Some($f::<ValveCommand>($($a),*)),
                services::HW_SERVOS => Some($f::<ServoCommand>($($a),*)),
                services::BULBS => Some($f::<Bulbs>($($a),*)),
                services::STATE => Some($f::<Estimate>($($a),*)),
                services::COMMAND => Some($f::<SupervisorCommand>($($a),*)),
                services::SUPERVISOR => Some($f::<SupervisorStatus>($($a),*)),
                services::MEMBERSHIP => Some($f::<Membership>($($a),*)),
                services::TRUTH | services::TRUTH_PHYSICS => Some($f::<Truth>($($a),*)),
                services::PLANT_TICK => Some($f::<PlantTick>($($a),*)),
                services::PLANT_EVENTS => Some($f::<PlantEventMsg>($($a),*)),
                services::STEP_LOG => Some($f::<StepLog>($($a),*)),
                services::RECORDER => Some($f::<RecorderProgress>($($a),*)),
                _ => None,
            }
        }
    }};
}

/// Where a service comes within a tick, for samples stamped at the same instant: the
/// order its publishers send in (the plant's encoders before its PSD frame, its events
/// before its tick record; the supervisor's status before its command).
pub fn rank(service: &str) -> usize {
    const ORDER: [&str; 16] = [
        services::RECORDER,
        services::HW_ENCODERS,
        services::HW_PSD,
        services::BULBS,
        services::STATE,
        services::SUPERVISOR,
        services::MEMBERSHIP,
        services::STEP_LOG,
        services::COMMAND,
        services::HW_SERVOS,
        services::HW_VALVES,
        services::TRUTH,
        services::TRUTH_PHYSICS,
        services::PLANT_EVENTS,
        services::PLANT_TICK,
        "",
    ];
    ORDER
        .iter()
        .position(|s| *s == service)
        .unwrap_or(ORDER.len())
}

/// A sample read from the local domain, to send.
#[derive(Debug, Clone)]
pub struct Item {
    /// When it was published.
    pub sent_ns: u64,
    /// [`rank`] of its service.
    pub rank: usize,
    /// Which outgoing route it is for.
    pub route: usize,
    /// The payload's bytes.
    pub bytes: Vec<u8>,
}

/// A local service the bridge sends to the other hosts.
pub trait Outgoing {
    /// The layout its samples have ([`layout`]).
    fn layout(&self) -> String;
    /// Appends every buffered sample to `out` as an [`Item`] of `route`; how many.
    fn drain(&self, route: usize, out: &mut Vec<Item>) -> anyhow::Result<usize>;
}

struct Out<T: Wire> {
    sub: Sub<T>,
    rank: usize,
}

impl<T: Wire> Outgoing for Out<T> {
    fn layout(&self) -> String {
        layout::<T>()
    }

    fn drain(&self, route: usize, out: &mut Vec<Item>) -> anyhow::Result<usize> {
        let mut n = 0;
        while let Some(s) = self.sub.try_recv()? {
            out.push(Item {
                sent_ns: s.sent_ns(),
                rank: self.rank,
                route,
                bytes: bytemuck::bytes_of(&s).to_vec(),
            });
            n += 1;
        }
        Ok(n)
    }
}

fn make_out<T: Wire>(node: &RigNode, service: &str) -> anyhow::Result<Box<dyn Outgoing>> {
    let sub = node.reader(&wire::Topic::<T>::named(service.to_string()))?;
    Ok(Box::new(Out {
        sub,
        rank: rank(service),
    }))
}

/// A reader of `service` for sending (no listener: the bridge waits on the service's
/// `.ready` itself, with the others').
pub fn outgoing(node: &RigNode, service: &str) -> anyhow::Result<Box<dyn Outgoing>> {
    with_payload!(service, make_out(node, service))
        .ok_or_else(|| anyhow::anyhow!("{service:?} is not a service of the rig"))?
}

/// Why a sample from another host was not published.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refused {
    /// It carries another layout (type, version or size) than this side's.
    Layout {
        /// The far side's, from the sample.
        theirs: String,
        /// This side's.
        ours: String,
    },
}

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refused::Layout { theirs, ours } => write!(
                f,
                "layout {theirs:?} is not this side's {ours:?} (another version of the rig)"
            ),
        }
    }
}

/// A service that comes from another host and is published here.
pub trait Incoming {
    /// Its layout ([`layout`]).
    fn layout(&self) -> &str;
    /// Publishes `bytes`, which came with `theirs` as their layout, if it is this side's.
    fn publish(&self, theirs: &str, bytes: &[u8]) -> anyhow::Result<Result<(), Refused>>;
}

struct In<T: Wire> {
    publisher: Pub<T>,
    layout: String,
}

impl<T: Wire> Incoming for In<T> {
    fn layout(&self) -> &str {
        &self.layout
    }

    fn publish(&self, theirs: &str, bytes: &[u8]) -> anyhow::Result<Result<(), Refused>> {
        if theirs != self.layout || bytes.len() != std::mem::size_of::<T>() {
            return Ok(Err(Refused::Layout {
                theirs: format!("{theirs} ({} bytes)", bytes.len()),
                ours: self.layout.clone(),
            }));
        }
        self.publisher
            .send(bytemuck::pod_read_unaligned::<T>(bytes))?;
        Ok(Ok(()))
    }
}

fn make_in<T: Wire>(node: &RigNode, service: &str) -> anyhow::Result<Box<dyn Incoming>> {
    let publisher = node.publisher(&wire::Topic::<T>::named(service.to_string()))?;
    Ok(Box::new(In::<T> {
        publisher,
        layout: layout::<T>(),
    }))
}

/// A publisher of `service` for what comes from another host (it wakes the service's
/// subscribers as the local publisher would).
pub fn incoming(node: &RigNode, service: &str) -> anyhow::Result<Box<dyn Incoming>> {
    with_payload!(service, make_in(node, service))
        .ok_or_else(|| anyhow::anyhow!("{service:?} is not a service of the rig"))?
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_rig_service_has_a_payload_and_its_layout_names_type_and_size() {
        for s in services::ALL {
            assert!(with_payload!(s, layout()).is_some(), "{s}");
            assert!(rank(s) < rank("float/plant/health"), "{s}");
        }
        assert_eq!(
            with_payload!(services::HW_VALVES, layout()).unwrap(),
            "float::ValveCommand::v1/64"
        );
        assert_eq!(
            with_payload!("float/robot-bridge/health", layout()).unwrap(),
            layout::<wire::Health>()
        );
        assert!(with_payload!("float/hw/valve", layout()).is_none());
        assert!(rank(services::HW_ENCODERS) < rank(services::HW_PSD));
        assert!(rank(services::SUPERVISOR) < rank(services::HW_VALVES));
        assert!(rank(services::PLANT_EVENTS) < rank(services::PLANT_TICK));
    }
}
