//! The wire form of a sample: a fixed header naming the sample's layout, then the sample's
//! bytes exactly as they sit in shared memory.
//!
//! The header carries the size, the alignment and a hash of the type name and of every field's
//! name, offset and size, so a peer built from other sample definitions is refused with an
//! error that says what differs, and its bytes are never read as ours.

use core::mem::{align_of, offset_of, size_of};

use caging_runtime::{
    AgentStatus, Control, Estimate, Pose2, RobotTruth, StepAck, Twist2, WorldState,
};

/// First bytes of every frame: "CGB1" (caging bridge, wire version 1).
pub const MAGIC: [u8; 4] = *b"CGB1";
/// magic (4) + size (4) + alignment (4) + reserved (4) + layout hash (8).
pub const HEADER_LEN: usize = 24;

/// One field of a sample type: name, byte offset, byte size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    pub name: &'static str,
    pub offset: usize,
    pub size: usize,
}

/// What a peer must agree on before its bytes are taken as a sample of ours.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    pub type_name: &'static str,
    pub size: usize,
    pub align: usize,
    /// Every leaf field (nested structs and arrays flattened to their first element's
    /// fields), in offset order.
    pub fields: Vec<Field>,
}

impl Layout {
    /// FNV-1a over the type name, size, alignment and every field's name, offset and size.
    pub fn hash(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |bytes: &[u8]| {
            for b in bytes {
                h ^= u64::from(*b);
                h = h.wrapping_mul(0x0100_0000_01b3);
            }
        };
        eat(self.type_name.as_bytes());
        eat(&(self.size as u64).to_le_bytes());
        eat(&(self.align as u64).to_le_bytes());
        for f in &self.fields {
            eat(f.name.as_bytes());
            eat(&(f.offset as u64).to_le_bytes());
            eat(&(f.size as u64).to_le_bytes());
        }
        h
    }

    /// The header every frame of this type starts with.
    pub fn header(&self) -> [u8; HEADER_LEN] {
        let mut header = [0u8; HEADER_LEN];
        header[0..4].copy_from_slice(&MAGIC);
        header[4..8].copy_from_slice(&(self.size as u32).to_le_bytes());
        header[8..12].copy_from_slice(&(self.align as u32).to_le_bytes());
        header[16..24].copy_from_slice(&self.hash().to_le_bytes());
        header
    }
}

/// A frame that is not a sample of the expected layout.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("a {type_name} frame of {len} bytes is shorter than its {HEADER_LEN}-byte header")]
    Short { type_name: &'static str, len: usize },
    #[error("a {type_name} frame starts with {found:02x?}, not the bridge's magic {MAGIC:02x?}")]
    BadMagic {
        type_name: &'static str,
        found: [u8; 4],
    },
    #[error(
        "the peer's {type_name} has another layout (size {peer_size}, alignment {peer_align}, \
         layout hash {peer_hash:#018x}; here: size {size}, alignment {align}, hash {hash:#018x}): \
         refusing its samples; build both hosts from the same sample definitions"
    )]
    LayoutMismatch {
        type_name: &'static str,
        peer_size: u32,
        peer_align: u32,
        peer_hash: u64,
        size: usize,
        align: usize,
        hash: u64,
    },
    #[error("a {type_name} frame carries {payload} payload bytes; the layout has {size}")]
    Length {
        type_name: &'static str,
        payload: usize,
        size: usize,
    },
}

/// A sample type the bridge carries: its layout, and its bytes in and out.
///
/// # Safety
/// Implement only for `#[repr(C)]` types made of integers and floats with every padding byte
/// spelled out as a field, so that every byte is initialised and every bit pattern is a valid
/// value (what `layout()` lists covers the whole type; a test checks it).
pub unsafe trait Wire: caging_runtime::ports::Sample {
    fn layout() -> Layout;
}

/// The frame of `value`: header then its bytes, appended to `out` (cleared first).
pub fn encode<T: Wire>(value: &T, header: &[u8; HEADER_LEN], out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(header);
    // SAFETY: `Wire` types have no uninitialised (padding) bytes, so all size_of::<T>() bytes
    // behind a valid reference are initialised and may be read as u8.
    let bytes =
        unsafe { core::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>()) };
    out.extend_from_slice(bytes);
}

/// The sample in `frame`, if its header matches `layout` (with `header` = `layout.header()`).
/// The value still has to be validated.
pub fn decode<T: Wire>(
    frame: &[u8],
    layout: &Layout,
    header: &[u8; HEADER_LEN],
) -> Result<T, FrameError> {
    let type_name = layout.type_name;
    if frame.len() < HEADER_LEN {
        return Err(FrameError::Short {
            type_name,
            len: frame.len(),
        });
    }
    let (head, payload) = frame.split_at(HEADER_LEN);
    if head[0..4] != MAGIC {
        return Err(FrameError::BadMagic {
            type_name,
            found: [head[0], head[1], head[2], head[3]],
        });
    }
    if head != header {
        let word = |i: usize| u32::from_le_bytes([head[i], head[i + 1], head[i + 2], head[i + 3]]);
        let mut hash = [0u8; 8];
        hash.copy_from_slice(&head[16..24]);
        return Err(FrameError::LayoutMismatch {
            type_name,
            peer_size: word(4),
            peer_align: word(8),
            peer_hash: u64::from_le_bytes(hash),
            size: layout.size,
            align: layout.align,
            hash: layout.hash(),
        });
    }
    if payload.len() != size_of::<T>() {
        return Err(FrameError::Length {
            type_name,
            payload: payload.len(),
            size: size_of::<T>(),
        });
    }
    // SAFETY: `payload` holds exactly size_of::<T>() bytes; read_unaligned needs no alignment;
    // every bit pattern is a valid `T` (the `Wire` contract), so any bytes give a valid value.
    Ok(unsafe { payload.as_ptr().cast::<T>().read_unaligned() })
}

/// Fields of `$outer` at `$base`: leaf fields by name, nested ones through their own list.
macro_rules! leaf {
    ($out:ident, $base:expr, $ty:ty, $name:literal, $field:ident) => {
        $out.push(Field {
            name: $name,
            offset: $base + offset_of!($ty, $field),
            size: size_of_field(|v: &$ty| &v.$field),
        })
    };
}

fn size_of_field<S, F>(_: impl Fn(&S) -> &F) -> usize {
    size_of::<F>()
}

fn pose(out: &mut Vec<Field>, base: usize) {
    leaf!(out, base, Pose2, "x", x);
    leaf!(out, base, Pose2, "y", y);
    leaf!(out, base, Pose2, "theta", theta);
}

fn twist(out: &mut Vec<Field>, base: usize) {
    leaf!(out, base, Twist2, "vx", vx);
    leaf!(out, base, Twist2, "vy", vy);
    leaf!(out, base, Twist2, "omega", omega);
}

/// An array of structs: the first element's fields, then the rest of the array as one field.
fn array_of(
    out: &mut Vec<Field>,
    name: &'static str,
    base: usize,
    element: usize,
    len: usize,
    fields: impl Fn(&mut Vec<Field>, usize),
) {
    fields(out, base);
    out.push(Field {
        name,
        offset: base + element,
        size: element * (len - 1),
    });
}

// SAFETY: repr(C), integers and floats only, padding spelled out as `_reserved`.
unsafe impl Wire for WorldState {
    fn layout() -> Layout {
        let mut f = Vec::new();
        leaf!(f, 0, WorldState, "tick", tick);
        leaf!(f, 0, WorldState, "sim_time_ns", sim_time_ns);
        leaf!(f, 0, WorldState, "truth_stamp_ns", truth_stamp_ns);
        pose(&mut f, offset_of!(WorldState, object_pose));
        twist(&mut f, offset_of!(WorldState, object_twist));
        leaf!(f, 0, WorldState, "robot_count", robot_count);
        leaf!(f, 0, WorldState, "object_at_goal", object_at_goal);
        leaf!(f, 0, WorldState, "_reserved", _reserved);
        let robots = offset_of!(WorldState, robots);
        array_of(
            &mut f,
            "robots[1..]",
            robots,
            size_of::<RobotTruth>(),
            caging_runtime::MAX_ROBOTS,
            |f, base| {
                pose(f, base + offset_of!(RobotTruth, pose));
                twist(f, base + offset_of!(RobotTruth, twist));
                leaf!(f, base, RobotTruth, "alive", alive);
                leaf!(f, base, RobotTruth, "present", present);
                leaf!(f, base, RobotTruth, "_reserved", _reserved);
            },
        );
        Layout {
            type_name: "caging::WorldState",
            size: size_of::<Self>(),
            align: align_of::<Self>(),
            fields: f,
        }
    }
}

// SAFETY: repr(C), integers and floats only, padding spelled out as `_reserved`.
unsafe impl Wire for Estimate {
    fn layout() -> Layout {
        let mut f = Vec::new();
        leaf!(f, 0, Estimate, "sequence", sequence);
        leaf!(f, 0, Estimate, "truth_tick", truth_tick);
        leaf!(f, 0, Estimate, "truth_stamp_ns", truth_stamp_ns);
        leaf!(f, 0, Estimate, "publish_stamp_ns", publish_stamp_ns);
        leaf!(f, 0, Estimate, "robot_id", robot_id);
        leaf!(f, 0, Estimate, "robot_count", robot_count);
        pose(&mut f, offset_of!(Estimate, own_pose));
        pose(&mut f, offset_of!(Estimate, object_pose));
        leaf!(f, 0, Estimate, "object_theta_bound", object_theta_bound);
        leaf!(f, 0, Estimate, "own_valid", own_valid);
        leaf!(f, 0, Estimate, "object_valid", object_valid);
        leaf!(f, 0, Estimate, "_reserved", _reserved);
        array_of(
            &mut f,
            "teammates[1..]",
            offset_of!(Estimate, teammates),
            size_of::<Pose2>(),
            caging_runtime::MAX_ROBOTS,
            pose,
        );
        leaf!(f, 0, Estimate, "teammate_valid", teammate_valid);
        Layout {
            type_name: "caging::Estimate",
            size: size_of::<Self>(),
            align: align_of::<Self>(),
            fields: f,
        }
    }
}

// SAFETY: repr(C), integers and floats only, padding spelled out as `_reserved`.
unsafe impl Wire for Control {
    fn layout() -> Layout {
        let mut f = Vec::new();
        leaf!(f, 0, Control, "sequence", sequence);
        leaf!(f, 0, Control, "estimate_sequence", estimate_sequence);
        leaf!(f, 0, Control, "truth_stamp_ns", truth_stamp_ns);
        leaf!(f, 0, Control, "truth_tick", truth_tick);
        leaf!(f, 0, Control, "publish_stamp_ns", publish_stamp_ns);
        leaf!(f, 0, Control, "robot_id", robot_id);
        leaf!(f, 0, Control, "mode", mode);
        leaf!(f, 0, Control, "drive", drive);
        leaf!(f, 0, Control, "_reserved", _reserved);
        twist(&mut f, offset_of!(Control, command));
        Layout {
            type_name: "caging::Control",
            size: size_of::<Self>(),
            align: align_of::<Self>(),
            fields: f,
        }
    }
}

// SAFETY: repr(C), integers and floats only, padding spelled out as `_reserved`.
unsafe impl Wire for AgentStatus {
    fn layout() -> Layout {
        let mut f = Vec::new();
        leaf!(f, 0, AgentStatus, "sequence", sequence);
        leaf!(f, 0, AgentStatus, "stamp_ns", stamp_ns);
        leaf!(f, 0, AgentStatus, "estimate_sequence", estimate_sequence);
        leaf!(f, 0, AgentStatus, "truth_tick", truth_tick);
        leaf!(f, 0, AgentStatus, "robot_id", robot_id);
        leaf!(f, 0, AgentStatus, "mode", mode);
        leaf!(f, 0, AgentStatus, "closure_claimed", closure_claimed);
        leaf!(f, 0, AgentStatus, "inputs_valid", inputs_valid);
        leaf!(f, 0, AgentStatus, "_reserved", _reserved);
        leaf!(f, 0, AgentStatus, "left_neighbour", left_neighbour);
        leaf!(f, 0, AgentStatus, "right_neighbour", right_neighbour);
        leaf!(f, 0, AgentStatus, "margin_left", margin_left);
        leaf!(f, 0, AgentStatus, "margin_right", margin_right);
        leaf!(f, 0, AgentStatus, "winding_margin", winding_margin);
        let stats = offset_of!(AgentStatus, loop_stats);
        use caging_runtime::LoopStats;
        leaf!(f, stats, LoopStats, "cycles", cycles);
        leaf!(f, stats, LoopStats, "overruns", overruns);
        leaf!(f, stats, LoopStats, "compute_ns_last", compute_ns_last);
        leaf!(f, stats, LoopStats, "compute_ns_max", compute_ns_max);
        leaf!(f, stats, LoopStats, "wake_late_ns_last", wake_late_ns_last);
        leaf!(f, stats, LoopStats, "wake_late_ns_max", wake_late_ns_max);
        leaf!(f, stats, LoopStats, "rejected_samples", rejected_samples);
        leaf!(f, 0, AgentStatus, "alive_view", alive_view);
        Layout {
            type_name: "caging::AgentStatus",
            size: size_of::<Self>(),
            align: align_of::<Self>(),
            fields: f,
        }
    }
}

// SAFETY: repr(C), integers only, padding spelled out as `_reserved`.
unsafe impl Wire for StepAck {
    fn layout() -> Layout {
        let mut f = Vec::new();
        leaf!(f, 0, StepAck, "tick", tick);
        leaf!(f, 0, StepAck, "lost_mask", lost_mask);
        leaf!(f, 0, StepAck, "source", source);
        leaf!(f, 0, StepAck, "_reserved", _reserved);
        Layout {
            type_name: "caging::StepAck",
            size: size_of::<Self>(),
            align: align_of::<Self>(),
            fields: f,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The listed fields tile the type with no gap and no overlap: no hidden padding (which
    /// would be uninitialised bytes on the wire) and no field left out of the hash.
    fn assert_tiles<T: Wire>() {
        let layout = T::layout();
        let mut fields = layout.fields.clone();
        fields.sort_by_key(|f| f.offset);
        let mut end = 0;
        for f in &fields {
            assert_eq!(
                f.offset, end,
                "{}: gap or overlap at {f:?}",
                layout.type_name
            );
            end = f.offset + f.size;
        }
        assert_eq!(
            end, layout.size,
            "{}: the fields stop short",
            layout.type_name
        );
        // SAFETY: type_name only returns the name given to the derive.
        assert_eq!(layout.type_name, unsafe {
            <T as iceoryx2::prelude::ZeroCopySend>::type_name()
        });
    }

    #[test]
    fn every_carried_layout_covers_its_type_byte_for_byte() {
        assert_tiles::<WorldState>();
        assert_tiles::<Estimate>();
        assert_tiles::<Control>();
        assert_tiles::<AgentStatus>();
        assert_tiles::<StepAck>();
    }

    #[test]
    fn a_sample_survives_encoding_and_decoding_bit_for_bit() {
        let layout = Control::layout();
        let header = layout.header();
        let mut value = Control::ZERO;
        value.sequence = 7;
        value.robot_id = 3;
        value.command.vx = -0.25;
        let mut frame = Vec::new();
        encode(&value, &header, &mut frame);
        assert_eq!(frame.len(), HEADER_LEN + size_of::<Control>());
        assert_eq!(decode::<Control>(&frame, &layout, &header), Ok(value));
    }

    #[test]
    fn a_peer_with_another_layout_is_refused_naming_both_layouts() {
        let ours = Control::layout();
        let mut theirs = ours.clone();
        theirs.fields.swap(0, 1);
        let mut frame = Vec::new();
        encode(&Control::ZERO, &theirs.header(), &mut frame);
        let err = decode::<Control>(&frame, &ours, &ours.header()).unwrap_err();
        assert!(matches!(err, FrameError::LayoutMismatch { .. }), "{err:?}");
        let text = err.to_string();
        assert!(text.contains("caging::Control"), "{text}");
        assert!(text.contains(&format!("{:#018x}", theirs.hash())), "{text}");
        assert!(text.contains(&format!("{:#018x}", ours.hash())), "{text}");
    }

    #[test]
    fn types_of_the_same_size_have_different_hashes() {
        let hashes = [
            WorldState::layout().hash(),
            Estimate::layout().hash(),
            Control::layout().hash(),
            AgentStatus::layout().hash(),
            StepAck::layout().hash(),
        ];
        for i in 0..hashes.len() {
            for j in i + 1..hashes.len() {
                assert_ne!(hashes[i], hashes[j]);
            }
        }
    }

    #[test]
    fn short_truncated_and_foreign_frames_are_refused() {
        let layout = Control::layout();
        let header = layout.header();
        assert!(matches!(
            decode::<Control>(&[1, 2, 3], &layout, &header),
            Err(FrameError::Short { len: 3, .. })
        ));
        let mut frame = Vec::new();
        encode(&Control::ZERO, &header, &mut frame);
        frame.pop();
        assert!(matches!(
            decode::<Control>(&frame, &layout, &header),
            Err(FrameError::Length { .. })
        ));
        frame[0] = b'X';
        assert!(matches!(
            decode::<Control>(&frame, &layout, &header),
            Err(FrameError::BadMagic { .. })
        ));
    }
}
