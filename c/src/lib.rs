//! A C API for testbed drivers: the hardware boundary's ports over the rig's own iceoryx2
//! transport, so a driver in C joins the rig with a static library and two headers
//! (`c/include/float_wire.h`, the generated payloads, and `c/include/float_driver.h`,
//! these functions). It does what the rig expects of a driver: the frames of a tick
//! published encoders first, each with its notify on `<service>.ready`, and the commands
//! of a tick taken by their stamp.
//!
//! Errors: a function that fails returns `NULL` or `-1` and leaves its message for
//! [`float_driver_error`] (per thread). No function panics across the boundary.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::ffi::{c_char, c_int, CStr, CString};
use std::path::Path;
use std::time::{Duration, Instant};

use float_shared::rig::transport::{Pub, RigNode, Sub};
use float_shared::rig::RigConfig;
use float_shared::wire::{topics, EncoderFrame, PsdFrame, ServoCommand, ValveCommand};

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn set_error(msg: impl std::fmt::Display) {
    let text = msg.to_string().replace('\0', " ");
    LAST_ERROR.with(|e| *e.borrow_mut() = CString::new(text).unwrap_or_default());
}

/// A driver's ports on a running rig (opaque to C).
pub struct FloatDriver {
    _node: RigNode,
    encoders: Pub<EncoderFrame>,
    psd: Pub<PsdFrame>,
    valves: Sub<ValveCommand>,
    servos: Sub<ServoCommand>,
    pending_valves: BTreeMap<u64, ValveCommand>,
    pending_servos: BTreeMap<u64, ServoCommand>,
}

impl FloatDriver {
    fn open(rig_file: &str, node: &str) -> anyhow::Result<Self> {
        let rig = RigConfig::from_file(Path::new(rig_file))?;
        let node = RigNode::new(&rig.ipc, node)?;
        Ok(Self {
            encoders: node.publisher(&topics::HW_ENCODERS)?,
            psd: node.publisher(&topics::HW_PSD)?,
            valves: node.subscriber(&topics::HW_VALVES)?,
            servos: node.reader(&topics::HW_SERVOS)?,
            _node: node,
            pending_valves: BTreeMap::new(),
            pending_servos: BTreeMap::new(),
        })
    }

    fn commands(
        &mut self,
        tick: u64,
        timeout: Duration,
    ) -> anyhow::Result<(Option<ValveCommand>, Option<ServoCommand>)> {
        let deadline = Instant::now() + timeout;
        loop {
            for s in self.servos.drain()? {
                self.pending_servos.insert(s.stamp.tick, s);
            }
            for v in self.valves.drain()? {
                self.pending_valves.insert(v.stamp.tick, v);
            }
            let (v, s) = (
                self.pending_valves.get(&tick).copied(),
                self.pending_servos.get(&tick).copied(),
            );
            let left = deadline.saturating_duration_since(Instant::now());
            if (v.is_some() && s.is_some()) || left.is_zero() {
                self.pending_valves.retain(|&k, _| k > tick);
                self.pending_servos.retain(|&k, _| k > tick);
                return Ok((v, s));
            }
            self.valves.wait(left.min(Duration::from_millis(50)))?;
        }
    }
}

/// Runs `f`, turning an error or a panic into `fail` and the thread's last error.
fn guarded<T>(fail: T, f: impl FnOnce() -> anyhow::Result<T>) -> T {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(Ok(v)) => v,
        Ok(Err(e)) => {
            set_error(format!("{e:#}"));
            fail
        }
        Err(_) => {
            set_error("internal error (panic) in float_driver");
            fail
        }
    }
}

/// # Safety
/// `p` is NULL or a NUL-terminated string.
unsafe fn str_arg<'a>(p: *const c_char, what: &str) -> anyhow::Result<&'a str> {
    anyhow::ensure!(!p.is_null(), "{what} is NULL");
    // SAFETY: the caller passes a NUL-terminated string.
    Ok(unsafe { CStr::from_ptr(p) }.to_str()?)
}

/// Joins the rig that the rig file `rig_file` describes (its iceoryx2 config and domain)
/// as the node `node_name`; `NULL` on failure.
///
/// # Safety
/// Both arguments are NUL-terminated strings.
#[no_mangle]
pub unsafe extern "C" fn float_driver_open(
    rig_file: *const c_char,
    node_name: *const c_char,
) -> *mut FloatDriver {
    guarded(std::ptr::null_mut(), || {
        // SAFETY: the caller passes NUL-terminated strings.
        let (rig, node) = unsafe {
            (
                str_arg(rig_file, "rig_file")?,
                str_arg(node_name, "node_name")?,
            )
        };
        Ok(Box::into_raw(Box::new(FloatDriver::open(rig, node)?)))
    })
}

/// Publishes one tick's frames: the encoder frame, then the PSD frame, each followed by
/// its notify; their stamps' `sent_ns` are set. 0, or -1 on failure.
///
/// # Safety
/// `d` comes from [`float_driver_open`]; `enc` and `psd` point to valid frames.
#[no_mangle]
pub unsafe extern "C" fn float_driver_publish(
    d: *mut FloatDriver,
    enc: *const EncoderFrame,
    psd: *const PsdFrame,
) -> c_int {
    guarded(-1, || {
        anyhow::ensure!(
            !d.is_null() && !enc.is_null() && !psd.is_null(),
            "NULL argument"
        );
        // SAFETY: the caller passes a live driver and valid frames.
        let (d, mut e, mut p) = unsafe { (&mut *d, *enc, *psd) };
        let now = float_shared::rig::sys::now_ns();
        (e.stamp.sent_ns, p.stamp.sent_ns) = (now, now);
        d.encoders.send(e)?;
        d.psd.send(p)?;
        Ok(0)
    })
}

/// Waits at most `timeout_s` for the valve and servo commands of `tick` and copies what
/// came into `valves` and `servos`: bit 1 set if the valve command came, bit 2 if the
/// servo command did (3: both); -1 on failure. Commands of earlier ticks are dropped.
///
/// # Safety
/// `d` comes from [`float_driver_open`]; `valves` and `servos` point to writable structs.
#[no_mangle]
pub unsafe extern "C" fn float_driver_commands(
    d: *mut FloatDriver,
    tick: u64,
    timeout_s: f64,
    valves: *mut ValveCommand,
    servos: *mut ServoCommand,
) -> c_int {
    guarded(-1, || {
        anyhow::ensure!(
            !d.is_null() && !valves.is_null() && !servos.is_null(),
            "NULL argument"
        );
        anyhow::ensure!(
            timeout_s.is_finite() && timeout_s >= 0.0,
            "timeout_s {timeout_s}"
        );
        // SAFETY: the caller passes a live driver.
        let d = unsafe { &mut *d };
        let (v, s) = d.commands(tick, Duration::from_secs_f64(timeout_s))?;
        let mut got = 0;
        if let Some(v) = v {
            // SAFETY: `valves` is writable (checked non-NULL).
            unsafe { *valves = v };
            got |= 1;
        }
        if let Some(s) = s {
            // SAFETY: `servos` is writable (checked non-NULL).
            unsafe { *servos = s };
            got |= 2;
        }
        Ok(got)
    })
}

/// Leaves the rig: closes the ports and the node. `NULL` is ignored.
///
/// # Safety
/// `d` comes from [`float_driver_open`] and is not used after.
#[no_mangle]
pub unsafe extern "C" fn float_driver_close(d: *mut FloatDriver) {
    if !d.is_null() {
        // SAFETY: `d` came from `Box::into_raw` in `float_driver_open`.
        drop(unsafe { Box::from_raw(d) });
    }
}

/// The message of this thread's last failure ("" if none); valid until the next call.
#[no_mangle]
pub extern "C" fn float_driver_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}
