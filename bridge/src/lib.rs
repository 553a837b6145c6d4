//! The rig's bridge between hosts: the services a split rig's `[bridge]` names, carried
//! between this host's iceoryx2 domain and the other hosts' over zenoh, byte for byte
//! (the published layout, its type name, version and size checked at both ends), with
//! the tick stamps as they were and the `.ready` wake-up raised again on the far side.
//!
//! One bridge runs per host, as a process of role `bridge` in the process list; `float
//! up --host NAME` starts it with the host's other processes. Only the hosts' bridges may
//! publish into the rig ([`link`]: zenoh's access control, by zenoh id, or by
//! certificate with `[bridge.tls]`).

pub mod link;
pub mod ports;
mod serve;

pub use serve::serve;
