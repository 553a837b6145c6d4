//! The byte layout of every wire payload, pinned: it is a contract with the testbed's
//! drivers, which read and write these structs from C by hand.
//!
//! Long (900 lines) because it lists every field of every payload with its offset: the
//! length is the contract written out.
//!
//! Two checks per payload:
//! - the layout: `offset_of!` of every field, `size_of` and `align_of`, against the
//!   numbers a C driver computes from the field list (each offset is the previous field's
//!   end, rounded up to the field's alignment; the comments show the sums), and a scan for
//!   implicit padding (a field not at the end of the one before, or a tail after the last);
//! - golden bytes: every field set to a distinct known value, the payload's bytes compared
//!   with bytes built independently, field by field in C order, by [`Le`]; so a
//!   reordered, resized or re-typed field fails. The expected bytes are also kept as hex
//!   under `tests/golden/<Type>.hex` (a reference for driver authors); rewrite them only
//!   on purpose, with `FLOAT_BLESS_WIRE=1 cargo test -p float-shared --test wire_layout`.
//!
//! Implicit padding: none. (`SupervisorStatus` v1 had 4 bytes at 52..56 between `_pad`
//! and `event_tick`, which no field covered: Rust does not promise their value, so they
//! could carry stale bytes onto the wire. v2 makes them part of an explicit
//! `_pad: [u8; 5]`; the offsets and bytes are otherwise those of v1.)

use std::fmt::Write as _;
use std::mem::{align_of, offset_of, size_of, size_of_val, MaybeUninit};
use std::path::PathBuf;
use std::ptr::addr_of_mut;

use float_shared::wire::{
    self, Bulbs, EncoderFrame, Estimate, Health, Membership, PlantEventMsg, PlantTick, PsdFrame,
    RecorderProgress, ServoCommand, Stamp, StepLog, SupervisorCommand, SupervisorStatus,
    TickRecord, Truth, ValveCommand,
};

// ---------------------------------------------------------------------------------------
// Layout: offsets, sizes, alignments, holes.
// ---------------------------------------------------------------------------------------

/// Checks a payload's layout: `size`, `align`, each field's offset (fields in declaration
/// order), and that the only gaps between fields (or after the last) are `holes`
/// (`(offset, length)`).
macro_rules! layout {
    ($t:ty, size $size:expr, align $align:expr, holes $holes:expr, { $($f:ident : $off:expr),* $(,)? }) => {{
        let name = stringify!($t);
        assert_eq!(size_of::<$t>(), $size, "size_of::<{name}>()");
        assert_eq!(align_of::<$t>(), $align, "align_of::<{name}>()");
        $(
            assert_eq!(offset_of!($t, $f), $off, "offset_of!({name}, {})", stringify!($f));
        )*
        let v = <$t>::default();
        let fields: &[(&str, usize, usize)] =
            &[$((stringify!($f), offset_of!($t, $f), size_of_val(&v.$f))),*];
        let holes: &[(usize, usize)] = &$holes;
        assert_eq!(find_holes(fields, size_of::<$t>()), holes, "implicit padding of {name}");
    }};
}

/// The gaps between consecutive fields and after the last: `(offset, length)`.
fn find_holes(fields: &[(&str, usize, usize)], size: usize) -> Vec<(usize, usize)> {
    let mut holes = Vec::new();
    let mut end = 0;
    for &(name, off, len) in fields {
        assert!(
            off >= end,
            "field {name} at {off} overlaps the one before (ends at {end})"
        );
        if off > end {
            holes.push((end, off - end));
        }
        end = off + len;
    }
    if size > end {
        holes.push((end, size - end));
    }
    holes
}

#[test]
fn stamp_layout() {
    layout!(Stamp, size 24, align 8, holes [], {
        tick: 0,     // u64
        tick_ns: 8,  // 0 + 8
        sent_ns: 16, // 8 + 8; end 24
    });
}

#[test]
fn boundary_layouts() {
    layout!(PsdFrame, size 128, align 8, holes [], {
        stamp: 0,   // Stamp, 24 bytes, align 8
        volts: 24,  // 0 + 24; [[f32; 4]; 6] = 96 bytes, align 4
        seen: 120,  // 24 + 96; u32
        _pad: 124,  // 120 + 4; u32; end 128
    });
    layout!(EncoderFrame, size 56, align 8, holes [], {
        stamp: 0,       // Stamp
        counts: 24,     // 0 + 24; [i32; 6] = 24 bytes
        prismatic: 48,  // 24 + 24; [u8; 2]
        gripper: 50,    // 48 + 2; [u8; 2]
        latched: 52,    // 50 + 2; u8
        _pad: 53,       // 52 + 1; [u8; 3]; end 56
    });
    layout!(ValveCommand, size 64, align 8, holes [], {
        stamp: 0,       // Stamp
        on_ns: 24,      // 0 + 24; [u32; 8] = 32 bytes
        period_ns: 56,  // 24 + 32; u32
        safe: 60,       // 56 + 4; u8
        _pad: 61,       // 60 + 1; [u8; 3]; end 64
    });
    layout!(ServoCommand, size 128, align 8, holes [], {
        stamp: 0,        // Stamp
        q_set: 24,       // 0 + 24; [f64; 6] = 48 bytes
        qd_ff: 72,       // 24 + 48; [f64; 6]
        hold: 120,       // 72 + 48; u8
        prismatic: 121,  // 120 + 1; [u8; 2]
        gripper: 123,    // 121 + 2; [u8; 2]
        _pad: 125,       // 123 + 2; [u8; 3]; end 128
    });
}

#[test]
fn control_layouts() {
    layout!(Bulbs, size 176, align 8, holes [], {
        stamp: 0,     // Stamp
        pos: 24,      // 0 + 24; [[f64; 2]; 6] = 96 bytes
        sigma: 120,   // 24 + 96; [f64; 6] = 48 bytes
        valid: 168,   // 120 + 48; u32
        _pad: 172,    // 168 + 4; u32; end 176
    });
    layout!(Estimate, size 456, align 8, holes [], {
        stamp: 0,             // Stamp
        x: 24,                // 0 + 24; [[f64; 3]; 3] = 72 bytes
        xd: 96,               // 24 + 72; [[f64; 3]; 3]
        var: 168,             // 96 + 72; [[f64; 6]; 3] = 144 bytes
        q: 312,               // 168 + 144; [f64; 6] = 48 bytes
        qd: 360,              // 312 + 48; [f64; 6]
        age_ns: 408,          // 360 + 48; [u64; 3] = 24 bytes
        valid: 432,           // 408 + 24; u32
        events_applied: 436,  // 432 + 4; u32
        bulbs_lost: 440,      // 436 + 4; u64 (440 is 8-aligned)
        outliers: 448,        // 440 + 8; u64; end 456
    });
    layout!(SupervisorCommand, size 192, align 8, holes [], {
        stamp: 0,        // Stamp
        nozzle_n: 24,    // 0 + 24; [f64; 8] = 64 bytes
        q_set: 88,       // 24 + 64; [f64; 6] = 48 bytes
        qd_ff: 136,      // 88 + 48; [f64; 6]
        active: 184,     // 136 + 48; u8
        prismatic: 185,  // 184 + 1; [u8; 2]
        gripper: 187,    // 185 + 2; [u8; 2]
        end: 189,        // 187 + 2; u8
        _pad: 190,       // 189 + 1; [u8; 2]; end 192
    });
    // IMPLICIT PADDING: `_pad` ends at 52, but `event_tick` is a u64 and C (and Rust)
    // align it to 56; the 4 bytes 52..56 belong to no field.
    layout!(SupervisorStatus, size 160, align 8, holes [], {
        stamp: 0,         // Stamp
        step: 24,         // 0 + 24; u32
        n_steps: 28,      // 24 + 4; u32
        progress: 32,     // 28 + 4; f64 (32 is 8-aligned)
        event_seq: 40,    // 32 + 8; u32
        event_kind: 44,   // 40 + 4; u8
        event_part: 45,   // 44 + 1; u8
        event_arm: 46,    // 45 + 1; u8
        event_table: 47,  // 46 + 1; u8
        event_slot: 48,   // 47 + 1; u8
        state: 49,        // 48 + 1; u8
        primitive: 50,    // 49 + 1; u8
        _pad: 51,         // 50 + 1; [u8; 5]; ends at 56
        event_tick: 56,   // 51 + 5; u64 (56 is 8-aligned)
        msg: 64,          // 56 + 8; [u8; 96]; end 160
    });
    layout!(Health, size 176, align 8, holes [], {
        stamp: 0,              // Stamp
        cycles: 24,            // 0 + 24; u64
        missed_deadlines: 32,  // 24 + 8; u64
        gaps: 40,              // 32 + 8; u64
        stale: 48,             // 40 + 8; u64
        rejected: 56,          // 48 + 8; u64
        compute_ns: 64,        // 56 + 8; u64
        state: 72,             // 64 + 8; u8
        _pad: 73,              // 72 + 1; [u8; 7]
        msg: 80,               // 73 + 7; [u8; 96]; end 176
    });
    assert_eq!(
        wire::MAX_PARTS,
        8,
        "the Membership offsets below assume MAX_PARTS = 8"
    );
    layout!(Membership, size 256, align 8, holes [], {
        stamp: 0,        // Stamp
        event_seq: 24,   // 0 + 24; u32
        n: 28,           // 24 + 4; u8
        docked: 29,      // 28 + 1; u8
        dock_table: 30,  // 29 + 1; u8
        dock_arm: 31,    // 30 + 1; u8
        dock_part: 32,   // 31 + 1; u8
        dock_slot: 33,   // 32 + 1; u8
        kind: 34,        // 33 + 1; [u8; 8]
        index: 42,       // 34 + 8; [u8; 8]
        slot: 50,        // 42 + 8; [u8; 8]
        _pad: 58,        // 50 + 8; [u8; 6]
        rel: 64,         // 58 + 6; [[f64; 3]; 8] = 192 bytes; end 256
    });
}

#[test]
fn record_layouts() {
    assert_eq!(
        wire::MAX_BODIES,
        17,
        "the Truth offsets below assume MAX_BODIES = 17"
    );
    layout!(Truth, size 1352, align 8, holes [], {
        stamp: 0,       // Stamp
        t_s: 24,        // 0 + 24; f64
        bodies: 32,     // 24 + 8; [[f64; 8]; 17] = 1088 bytes
        systems: 1120,  // 32 + 1088; [[f64; 8]; 3] = 192 bytes
        n: 1312,        // 1120 + 192; u32
        latched: 1316,  // 1312 + 4; u32
        thrust: 1320,   // 1316 + 4; [[f64; 2]; 2] = 32 bytes; end 1352
    });
    layout!(PlantTick, size 368, align 8, holes [], {
        stamp: 0,            // Stamp
        t_s: 24,             // 0 + 24; f64
        thrust: 32,          // 24 + 8; [[f64; 2]; 2] = 32 bytes
        point: 64,           // 32 + 32; [[f64; 2]; 2]
        nozzle_n: 96,        // 64 + 32; [f64; 8] = 64 bytes
        valves_open_s: 160,  // 96 + 64; f64
        valves: 168,         // 160 + 8; ValveCommand, 64 bytes, align 8
        servos: 232,         // 168 + 64; ServoCommand, 128 bytes, align 8
        fresh: 360,          // 232 + 128; u8
        joints_held: 361,    // 360 + 1; u8
        _pad: 362,           // 361 + 1; [u8; 6]; end 368
    });
    layout!(PlantEventMsg, size 80, align 8, holes [], {
        stamp: 0,         // Stamp
        t_s: 24,          // 0 + 24; f64
        kind: 32,         // 24 + 8; u8
        arm: 33,          // 32 + 1; u8
        table: 34,        // 33 + 1; u8
        has_energy: 35,   // 34 + 1; u8
        part: 36,         // 35 + 1; u32 (36 is 4-aligned)
        slot: 40,         // 36 + 4; u32
        to: 44,           // 40 + 4; u32
        offset_m: 48,     // 44 + 4; f64 (48 is 8-aligned)
        offset_rad: 56,   // 48 + 8; f64
        ke_before: 64,    // 56 + 8; f64
        ke_after: 72,     // 64 + 8; f64; end 80
    });
    layout!(StepLog, size 208, align 8, holes [], {
        stamp: 0,        // Stamp
        t_s: 24,         // 0 + 24; f64
        rates: 32,       // 24 + 8; [[f64; 3]; 3] = 72 bytes
        step: 104,       // 32 + 72; u32
        primitive: 108,  // 104 + 4; u8
        node: 109,       // 108 + 1; u8
        _pad: 110,       // 109 + 1; [u8; 2]
        event: 112,      // 110 + 2; [u8; 96]; end 208
    });
    layout!(TickRecord, size 88, align 8, holes [], {
        tick: 0,         // u64
        due_ns: 8,       // 0 + 8; u64
        start_ns: 16,    // 8 + 8; u64
        recv_ns: 24,     // 16 + 8; u64
        sent_ns: 32,     // 24 + 8; u64
        compute_ns: 40,  // 32 + 8; u64
        cpu_ns: 48,      // 40 + 8; u64
        runq_ns: 56,     // 48 + 8; u64
        parts_ns: 64,    // 56 + 8; [u64; 3]; end 88
    });
    layout!(RecorderProgress, size 56, align 8, holes [], {
        stamp: 0,        // Stamp
        samples: 24,     // 0 + 24; u64
        lost: 32,        // 24 + 8; u64
        bytes: 40,       // 32 + 8; u64
        flushed_ns: 48,  // 40 + 8; u64; end 56
    });
}

// ---------------------------------------------------------------------------------------
// Golden bytes.
// ---------------------------------------------------------------------------------------

/// Little-endian bytes built field by field in C order: what a C driver reads and
/// writes, independent of the Rust structs.
#[derive(Default)]
struct Le(Vec<u8>);

impl Le {
    fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn i32(&mut self, v: i32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u64(&mut self, v: u64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn f32(&mut self, v: f32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn f64(&mut self, v: f64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// `n` zero bytes: a reserved field (or a hole).
    fn pad(&mut self, n: usize) -> &mut Self {
        self.0.resize(self.0.len() + n, 0);
        self
    }
    /// A 96-byte text field: the UTF-8 bytes, NUL padded.
    fn text(&mut self, s: &str) -> &mut Self {
        assert!(s.len() <= 96);
        self.0.extend_from_slice(s.as_bytes());
        self.pad(96 - s.len())
    }
    /// The test's [`Stamp`]: tick, tick_ns, sent_ns.
    fn stamp(&mut self) -> &mut Self {
        self.u64(TICK).u64(TICK_NS).u64(SENT_NS)
    }
}

const TICK: u64 = 0x0102_0304_0506_0708;
const TICK_NS: u64 = 0x1112_1314_1516_1718;
const SENT_NS: u64 = 0x2122_2324_2526_2728;

fn stamp() -> Stamp {
    Stamp {
        tick: TICK,
        tick_ns: TICK_NS,
        sent_ns: SENT_NS,
    }
}

fn text(s: &str) -> [u8; 96] {
    let mut f = [0; 96];
    wire::set_msg(&mut f, s);
    f
}

/// The bytes of a payload without implicit padding (every byte belongs to a field).
fn bytes_of<T: Copy>(x: &T) -> &[u8] {
    // SAFETY: `T` is a `#[repr(C)]` payload whose layout test shows no padding, so all
    // `size_of::<T>()` bytes are initialized field bytes.
    unsafe { std::slice::from_raw_parts(x as *const T as *const u8, size_of::<T>()) }
}

/// The hex form of the golden files: 16 bytes a line, each line led by its offset.
fn hex(bytes: &[u8]) -> String {
    let mut s = String::new();
    for (i, line) in bytes.chunks(16).enumerate() {
        write!(s, "{:04x}:", i * 16).unwrap();
        for b in line {
            write!(s, " {b:02x}").unwrap();
        }
        s.push('\n');
    }
    s
}

/// Compares a payload's bytes with the independently built ones (and the golden file).
fn check(name: &str, got: &[u8], expected: &Le) {
    let want = &expected.0;
    assert_eq!(
        got.len(),
        want.len(),
        "{name}: the builder has {} bytes",
        want.len()
    );
    if let Some(i) = (0..got.len()).find(|&i| got[i] != want[i]) {
        let (a, b) = (i.saturating_sub(8), (i + 8).min(got.len()));
        panic!(
            "{name}: first differing byte at offset {i}\n  payload {:02x?}\n  builder {:02x?} (bytes {a}..{b})",
            &got[a..b],
            &want[a..b]
        );
    }
    let path: PathBuf = [
        env!("CARGO_MANIFEST_DIR"),
        "tests",
        "golden",
        &format!("{name}.hex"),
    ]
    .iter()
    .collect();
    let text = hex(want);
    if std::env::var_os("FLOAT_BLESS_WIRE").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &text).unwrap();
        return;
    }
    let stored = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (write it with FLOAT_BLESS_WIRE=1)", path.display()));
    assert!(
        stored == text,
        "{name}: the bytes differ from {} (a wire change: bump the type's version and bless)",
        path.display()
    );
}

#[test]
fn stamp_bytes() {
    let mut e = Le::default();
    e.stamp();
    check("Stamp", bytes_of(&stamp()), &e);
}

fn volts(b: usize, k: usize) -> f32 {
    -3.0 + 0.5 * (4 * b + k) as f32
}

#[test]
fn psd_frame_bytes() {
    let x = PsdFrame {
        stamp: stamp(),
        volts: std::array::from_fn(|b| std::array::from_fn(|k| volts(b, k))),
        seen: 0xa1b2_c3d4,
        _pad: 0,
    };
    let mut e = Le::default();
    e.stamp();
    for b in 0..6 {
        for k in 0..4 {
            e.f32(volts(b, k));
        }
    }
    e.u32(0xa1b2_c3d4).pad(4);
    check("PsdFrame", bytes_of(&x), &e);
}

fn count(i: usize) -> i32 {
    (i as i32 - 3) * 100_003
}

#[test]
fn encoder_frame_bytes() {
    let x = EncoderFrame {
        stamp: stamp(),
        counts: std::array::from_fn(count),
        prismatic: [0x11, 0x12],
        gripper: [0x21, 0x22],
        latched: 0x31,
        _pad: [0; 3],
    };
    let mut e = Le::default();
    e.stamp();
    for i in 0..6 {
        e.i32(count(i));
    }
    e.u8(0x11).u8(0x12).u8(0x21).u8(0x22).u8(0x31).pad(3);
    check("EncoderFrame", bytes_of(&x), &e);
}

fn on_ns(i: usize) -> u32 {
    1_000_000 + 12_345 * i as u32
}

fn valve_command() -> ValveCommand {
    ValveCommand {
        stamp: stamp(),
        on_ns: std::array::from_fn(on_ns),
        period_ns: 0x0098_9680,
        safe: 0x5a,
        _pad: [0; 3],
    }
}

fn le_valve_command(e: &mut Le) {
    e.stamp();
    for i in 0..8 {
        e.u32(on_ns(i));
    }
    e.u32(0x0098_9680).u8(0x5a).pad(3);
}

#[test]
fn valve_command_bytes() {
    let mut e = Le::default();
    le_valve_command(&mut e);
    check("ValveCommand", bytes_of(&valve_command()), &e);
}

fn q_set(i: usize) -> f64 {
    0.125 * (i + 1) as f64 - 0.5
}

fn qd_ff(i: usize) -> f64 {
    -1.5 * (i + 1) as f64
}

fn servo_command() -> ServoCommand {
    ServoCommand {
        stamp: stamp(),
        q_set: std::array::from_fn(q_set),
        qd_ff: std::array::from_fn(qd_ff),
        hold: 0x41,
        prismatic: [0x42, 0x43],
        gripper: [0x44, 0x45],
        _pad: [0; 3],
    }
}

fn le_servo_command(e: &mut Le) {
    e.stamp();
    for i in 0..6 {
        e.f64(q_set(i));
    }
    for i in 0..6 {
        e.f64(qd_ff(i));
    }
    e.u8(0x41).u8(0x42).u8(0x43).u8(0x44).u8(0x45).pad(3);
}

#[test]
fn servo_command_bytes() {
    let mut e = Le::default();
    le_servo_command(&mut e);
    check("ServoCommand", bytes_of(&servo_command()), &e);
}

fn pos(b: usize, k: usize) -> f64 {
    if k == 0 {
        b as f64 + 0.25
    } else {
        -(b as f64) - 0.5
    }
}

fn sigma(b: usize) -> f64 {
    1.0 / (1u64 << (b + 4)) as f64
}

#[test]
fn bulbs_bytes() {
    let x = Bulbs {
        stamp: stamp(),
        pos: std::array::from_fn(|b| std::array::from_fn(|k| pos(b, k))),
        sigma: std::array::from_fn(sigma),
        valid: 0xb0b1_b2b3,
        _pad: 0,
    };
    let mut e = Le::default();
    e.stamp();
    for b in 0..6 {
        e.f64(pos(b, 0)).f64(pos(b, 1));
    }
    for b in 0..6 {
        e.f64(sigma(b));
    }
    e.u32(0xb0b1_b2b3).pad(4);
    check("Bulbs", bytes_of(&x), &e);
}

/// A distinct value per system `s` and index `k`, per field `f`.
fn sv(f: usize, s: usize, k: usize) -> f64 {
    (f * 100 + s * 10 + k) as f64 * 0.25 - 37.5
}

#[test]
fn estimate_bytes() {
    let x = Estimate {
        stamp: stamp(),
        x: std::array::from_fn(|s| std::array::from_fn(|k| sv(1, s, k))),
        xd: std::array::from_fn(|s| std::array::from_fn(|k| sv(2, s, k))),
        var: std::array::from_fn(|s| std::array::from_fn(|k| sv(3, s, k))),
        q: std::array::from_fn(|i| sv(4, 0, i)),
        qd: std::array::from_fn(|i| sv(5, 0, i)),
        age_ns: std::array::from_fn(|s| 0x0a0b_0c0d_0000_0000 + s as u64),
        valid: 0xc1c2_c3c4,
        events_applied: 0xd1d2_d3d4,
        bulbs_lost: 0xe1e2_e3e4_e5e6_e7e8,
        outliers: 0xf1f2_f3f4_f5f6_f7f8,
    };
    let mut e = Le::default();
    e.stamp();
    for (f, n) in [(1, 3), (2, 3), (3, 6)] {
        for s in 0..3 {
            for k in 0..n {
                e.f64(sv(f, s, k));
            }
        }
    }
    for f in [4, 5] {
        for i in 0..6 {
            e.f64(sv(f, 0, i));
        }
    }
    for s in 0..3 {
        e.u64(0x0a0b_0c0d_0000_0000 + s as u64);
    }
    e.u32(0xc1c2_c3c4)
        .u32(0xd1d2_d3d4)
        .u64(0xe1e2_e3e4_e5e6_e7e8)
        .u64(0xf1f2_f3f4_f5f6_f7f8);
    check("Estimate", bytes_of(&x), &e);
}

#[test]
fn supervisor_command_bytes() {
    let x = SupervisorCommand {
        stamp: stamp(),
        nozzle_n: std::array::from_fn(|i| sv(6, 0, i)),
        q_set: std::array::from_fn(q_set),
        qd_ff: std::array::from_fn(qd_ff),
        active: 0x51,
        prismatic: [0x52, 0x53],
        gripper: [0x54, 0x55],
        end: 0x56,
        _pad: [0; 2],
    };
    let mut e = Le::default();
    e.stamp();
    for i in 0..8 {
        e.f64(sv(6, 0, i));
    }
    for i in 0..6 {
        e.f64(q_set(i));
    }
    for i in 0..6 {
        e.f64(qd_ff(i));
    }
    e.u8(0x51)
        .u8(0x52)
        .u8(0x53)
        .u8(0x54)
        .u8(0x55)
        .u8(0x56)
        .pad(2);
    check("SupervisorCommand", bytes_of(&x), &e);
}

const STATUS_MSG: &str = "step 3 of 9: PDK W2 → MS";

#[test]
fn supervisor_status_bytes() {
    // Built in zeroed memory, field by field, as when it had implicit padding (v1); v2 has
    // none, so a value built in Rust would do as well.
    let mut m = MaybeUninit::<SupervisorStatus>::zeroed();
    let p = m.as_mut_ptr();
    // SAFETY: every write is to a field of the zeroed allocation, in bounds and aligned.
    unsafe {
        addr_of_mut!((*p).stamp).write(stamp());
        addr_of_mut!((*p).step).write(0x1122_3344);
        addr_of_mut!((*p).n_steps).write(0x5566_7788);
        addr_of_mut!((*p).progress).write(0.375);
        addr_of_mut!((*p).event_seq).write(0x99aa_bbcc);
        addr_of_mut!((*p).event_kind).write(0x61);
        addr_of_mut!((*p).event_part).write(0x62);
        addr_of_mut!((*p).event_arm).write(0x63);
        addr_of_mut!((*p).event_table).write(0x64);
        addr_of_mut!((*p).event_slot).write(0x65);
        addr_of_mut!((*p).state).write(0x66);
        addr_of_mut!((*p).primitive).write(0x67);
        addr_of_mut!((*p)._pad).write([0; 5]);
        addr_of_mut!((*p).event_tick).write(0x8877_6655_4433_2211);
        addr_of_mut!((*p).msg).write(text(STATUS_MSG));
    }
    // SAFETY: zeroed, then fields written: all 160 bytes are initialized.
    let got = unsafe {
        std::slice::from_raw_parts(m.as_ptr() as *const u8, size_of::<SupervisorStatus>())
    };
    let mut e = Le::default();
    e.stamp()
        .u32(0x1122_3344)
        .u32(0x5566_7788)
        .f64(0.375)
        .u32(0x99aa_bbcc)
        .u8(0x61)
        .u8(0x62)
        .u8(0x63)
        .u8(0x64)
        .u8(0x65)
        .u8(0x66)
        .u8(0x67)
        .pad(5) // _pad (v1: 1 byte, then 4 of implicit padding)
        .u64(0x8877_6655_4433_2211)
        .text(STATUS_MSG);
    check("SupervisorStatus", got, &e);
    // SAFETY: every field was written above.
    let s = unsafe { m.assume_init() };
    assert_eq!(wire::msg(&s.msg), STATUS_MSG);
}

#[test]
fn health_bytes() {
    let k = |i: u64| 0x1000_0000_0000_0001u64.wrapping_mul(i) ^ 0x00a0_00b0_00c0_00d0;
    let x = Health {
        stamp: stamp(),
        cycles: k(1),
        missed_deadlines: k(2),
        gaps: k(3),
        stale: k(4),
        rejected: k(5),
        compute_ns: k(6),
        state: 0x71,
        _pad: [0; 7],
        msg: text("running, 0 missed"),
    };
    let mut e = Le::default();
    e.stamp();
    for i in 1..=6 {
        e.u64(k(i));
    }
    e.u8(0x71).pad(7).text("running, 0 missed");
    check("Health", bytes_of(&x), &e);
}

fn rel(i: usize, k: usize) -> f64 {
    i as f64 + 0.125 * k as f64 - 4.0
}

#[test]
fn membership_bytes() {
    let x = Membership {
        stamp: stamp(),
        event_seq: 0x0bad_cafe,
        n: 0x81,
        docked: 0x82,
        dock_table: 0x83,
        dock_arm: 0x84,
        dock_part: 0x85,
        dock_slot: 0x86,
        kind: std::array::from_fn(|i| 0x90 + i as u8),
        index: std::array::from_fn(|i| 0xa0 + i as u8),
        slot: std::array::from_fn(|i| 0xb0 + i as u8),
        _pad: [0; 6],
        rel: std::array::from_fn(|i| std::array::from_fn(|k| rel(i, k))),
    };
    let mut e = Le::default();
    e.stamp().u32(0x0bad_cafe);
    for v in 0x81..=0x86 {
        e.u8(v);
    }
    for base in [0x90, 0xa0, 0xb0] {
        for i in 0..8 {
            e.u8(base + i);
        }
    }
    e.pad(6);
    for i in 0..8 {
        for k in 0..3 {
            e.f64(rel(i, k));
        }
    }
    check("Membership", bytes_of(&x), &e);
}

#[test]
fn truth_bytes() {
    let x = Truth {
        stamp: stamp(),
        t_s: 12.75,
        bodies: std::array::from_fn(|b| std::array::from_fn(|k| (b * 8 + k) as f64 + 0.5)),
        systems: std::array::from_fn(|s| std::array::from_fn(|k| -((s * 8 + k) as f64) - 0.75)),
        n: 0x1234_5678,
        latched: 0x9abc_def0,
        thrust: std::array::from_fn(|t| std::array::from_fn(|k| sv(7, t, k))),
    };
    let mut e = Le::default();
    e.stamp().f64(12.75);
    for b in 0..17 {
        for k in 0..8 {
            e.f64((b * 8 + k) as f64 + 0.5);
        }
    }
    for s in 0..3 {
        for k in 0..8 {
            e.f64(-((s * 8 + k) as f64) - 0.75);
        }
    }
    e.u32(0x1234_5678).u32(0x9abc_def0);
    for t in 0..2 {
        e.f64(sv(7, t, 0)).f64(sv(7, t, 1));
    }
    check("Truth", bytes_of(&x), &e);
}

#[test]
fn plant_tick_bytes() {
    let x = PlantTick {
        stamp: stamp(),
        t_s: 3.5,
        thrust: std::array::from_fn(|t| std::array::from_fn(|k| sv(8, t, k))),
        point: std::array::from_fn(|t| std::array::from_fn(|k| sv(9, t, k))),
        nozzle_n: std::array::from_fn(|i| sv(10, 0, i)),
        valves_open_s: 0.0625,
        valves: valve_command(),
        servos: servo_command(),
        fresh: 0x91,
        joints_held: 0x92,
        _pad: [0; 6],
    };
    let mut e = Le::default();
    e.stamp().f64(3.5);
    for f in [8, 9] {
        for t in 0..2 {
            e.f64(sv(f, t, 0)).f64(sv(f, t, 1));
        }
    }
    for i in 0..8 {
        e.f64(sv(10, 0, i));
    }
    e.f64(0.0625);
    le_valve_command(&mut e);
    le_servo_command(&mut e);
    e.u8(0x91).u8(0x92).pad(6);
    check("PlantTick", bytes_of(&x), &e);
}

#[test]
fn plant_event_bytes() {
    let x = PlantEventMsg {
        stamp: stamp(),
        t_s: 42.5,
        kind: 0xa1,
        arm: 0xa2,
        table: 0xa3,
        has_energy: 0xa4,
        part: 0xa5a6_a7a8,
        slot: 0xb5b6_b7b8,
        to: 0xc5c6_c7c8,
        offset_m: 0.001_953_125,
        offset_rad: -0.015_625,
        ke_before: 1.5,
        ke_after: -2.25,
    };
    let mut e = Le::default();
    e.stamp()
        .f64(42.5)
        .u8(0xa1)
        .u8(0xa2)
        .u8(0xa3)
        .u8(0xa4)
        .u32(0xa5a6_a7a8)
        .u32(0xb5b6_b7b8)
        .u32(0xc5c6_c7c8)
        .f64(0.001_953_125)
        .f64(-0.015_625)
        .f64(1.5)
        .f64(-2.25);
    check("PlantEventMsg", bytes_of(&x), &e);
}

#[test]
fn step_log_bytes() {
    let x = StepLog {
        stamp: stamp(),
        t_s: 7.25,
        rates: std::array::from_fn(|s| std::array::from_fn(|k| sv(11, s, k))),
        step: 0xdead_beef,
        primitive: 0xb1,
        node: 0xb2,
        _pad: [0; 2],
        event: text("dock+"),
    };
    let mut e = Le::default();
    e.stamp().f64(7.25);
    for s in 0..3 {
        for k in 0..3 {
            e.f64(sv(11, s, k));
        }
    }
    e.u32(0xdead_beef).u8(0xb1).u8(0xb2).pad(2).text("dock+");
    check("StepLog", bytes_of(&x), &e);
}

#[test]
fn tick_record_bytes() {
    let v = |i: u64| 0x0101_0101_0101_0101u64 * (i + 1) + 0x00f0_0000_0000_000f;
    let x = TickRecord {
        tick: v(0),
        due_ns: v(1),
        start_ns: v(2),
        recv_ns: v(3),
        sent_ns: v(4),
        compute_ns: v(5),
        cpu_ns: v(6),
        runq_ns: v(7),
        parts_ns: [v(8), v(9), v(10)],
    };
    let mut e = Le::default();
    for i in 0..11 {
        e.u64(v(i));
    }
    check("TickRecord", bytes_of(&x), &e);
}

#[test]
fn recorder_progress_bytes() {
    let x = RecorderProgress {
        stamp: stamp(),
        samples: 0x3132_3334_3536_3738,
        lost: 0x4142_4344_4546_4748,
        bytes: 0x5152_5354_5556_5758,
        flushed_ns: 0x6162_6364_6566_6768,
    };
    let mut e = Le::default();
    e.stamp()
        .u64(0x3132_3334_3536_3738)
        .u64(0x4142_4344_4546_4748)
        .u64(0x5152_5354_5556_5758)
        .u64(0x6162_6364_6566_6768);
    check("RecorderProgress", bytes_of(&x), &e);
}
