//! Reading back the protobuf messages the SDK's `Encode` derive writes. The SDK encodes only,
//! so `caging report` needs a reader: this one knows the wire format and the field numbers the
//! derive gives (declaration order, from 1), and nothing else; the types' schemas are the
//! derive's. [`message!`] declares a type for both sides at once, so they cannot drift apart.

use foxglove::Schema;
use foxglove::prost_types::field_descriptor_proto::Label;
use foxglove::prost_types::{DescriptorProto, FileDescriptorSet};
use prost::Message as _;

const VARINT: u32 = 0;
const FIXED64: u32 = 1;
const LEN: u32 = 2;
const FIXED32: u32 = 5;

/// Why a recorded protobuf message does not read back.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum WireError {
    #[error("the message ends inside a field")]
    Truncated,
    #[error("a varint longer than 10 bytes")]
    LongVarint,
    #[error("wire type {found} where wire type {expected} was expected")]
    WireType { found: u32, expected: u32 },
    #[error("unknown wire type {0}")]
    UnknownWireType(u32),
    #[error("{value} does not fit a {what}")]
    OutOfRange { value: u64, what: &'static str },
    #[error("{field}: {len} elements, at most {max} fit")]
    TooLong {
        field: &'static str,
        len: usize,
        max: usize,
    },
    #[error("a string that is not UTF-8")]
    NotUtf8,
}

/// The bytes of one message still to read.
pub struct Reader<'a>(&'a [u8]);

impl<'a> Reader<'a> {
    fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], WireError> {
        if n > self.0.len() {
            return Err(WireError::Truncated);
        }
        let (head, rest) = self.0.split_at(n);
        self.0 = rest;
        Ok(head)
    }

    fn varint(&mut self) -> Result<u64, WireError> {
        let mut value = 0u64;
        for k in 0..10 {
            let byte = self.take(1)?[0];
            value |= u64::from(byte & 0x7f) << (7 * k);
            if byte & 0x80 == 0 {
                return Ok(value);
            }
        }
        Err(WireError::LongVarint)
    }

    fn fixed64(&mut self) -> Result<u64, WireError> {
        let bytes = self.take(8)?;
        Ok(u64::from_le_bytes(bytes.try_into().expect("took 8 bytes")))
    }

    fn delimited(&mut self) -> Result<&'a [u8], WireError> {
        let len = self.varint()?;
        let len = usize::try_from(len).map_err(|_| WireError::Truncated)?;
        self.take(len)
    }

    /// Steps over a field this reader does not know (protobuf's rule for unknown fields).
    pub fn skip(&mut self, wire: u32) -> Result<(), WireError> {
        match wire {
            VARINT => self.varint().map(drop),
            FIXED64 => self.take(8).map(drop),
            LEN => self.delimited().map(drop),
            FIXED32 => self.take(4).map(drop),
            other => Err(WireError::UnknownWireType(other)),
        }
    }
}

fn expect_wire(found: u32, expected: u32) -> Result<(), WireError> {
    if found == expected {
        Ok(())
    } else {
        Err(WireError::WireType { found, expected })
    }
}

/// A value of one field, as the SDK's `ProtobufField` writes it.
pub trait Field: Sized + Default {
    /// The wire type of one value.
    const WIRE: u32;

    /// Reads one value of wire type [`Field::WIRE`].
    fn read(r: &mut Reader<'_>) -> Result<Self, WireError>;

    /// Reads the field's next occurrence into `self`.
    fn merge(&mut self, wire: u32, r: &mut Reader<'_>) -> Result<(), WireError> {
        expect_wire(wire, Self::WIRE)?;
        *self = Self::read(r)?;
        Ok(())
    }
}

/// A message: its fields by number.
pub trait Message: Default {
    fn merge_field(&mut self, number: u32, wire: u32, r: &mut Reader<'_>) -> Result<(), WireError>;
}

/// Reads a whole top-level message (the SDK writes it without a length prefix).
pub fn decode<T: Message>(bytes: &[u8]) -> Result<T, WireError> {
    let mut message = T::default();
    let mut r = Reader(bytes);
    while !r.is_empty() {
        let key = r.varint()?;
        let number = u32::try_from(key >> 3).map_err(|_| WireError::OutOfRange {
            value: key >> 3,
            what: "field number",
        })?;
        message.merge_field(number, (key & 7) as u32, &mut r)?;
    }
    Ok(message)
}

macro_rules! unsigned_field {
    ($($ty:ty),*) => {$(
        impl Field for $ty {
            const WIRE: u32 = VARINT;
            fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
                let value = r.varint()?;
                <$ty>::try_from(value).map_err(|_| WireError::OutOfRange {
                    value,
                    what: stringify!($ty),
                })
            }
        }
    )*};
}
unsigned_field!(u8, u32, u64, usize);

/// `sint32`: zigzag.
impl Field for i32 {
    const WIRE: u32 = VARINT;
    fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
        let value = r.varint()?;
        let zigzag = u32::try_from(value).map_err(|_| WireError::OutOfRange {
            value,
            what: "sint32",
        })?;
        Ok(((zigzag >> 1) as i32) ^ -((zigzag & 1) as i32))
    }
}

impl Field for bool {
    const WIRE: u32 = VARINT;
    fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
        match r.varint()? {
            0 => Ok(false),
            1 => Ok(true),
            value => Err(WireError::OutOfRange {
                value,
                what: "bool",
            }),
        }
    }
}

impl Field for f64 {
    const WIRE: u32 = FIXED64;
    fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
        r.fixed64().map(f64::from_bits)
    }
}

impl Field for String {
    const WIRE: u32 = LEN;
    fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
        let bytes = r.delimited()?;
        String::from_utf8(bytes.to_vec()).map_err(|_| WireError::NotUtf8)
    }
}

/// A repeated field: one element per occurrence (how the SDK writes it), or packed (how
/// other protobuf writers may).
impl<T: Field> Field for Vec<T> {
    const WIRE: u32 = T::WIRE;

    fn read(r: &mut Reader<'_>) -> Result<Self, WireError> {
        Ok(vec![T::read(r)?])
    }

    fn merge(&mut self, wire: u32, r: &mut Reader<'_>) -> Result<(), WireError> {
        if wire == T::WIRE {
            self.push(T::read(r)?);
        } else if wire == LEN {
            let mut packed = Reader(r.delimited()?);
            while !packed.is_empty() {
                self.push(T::read(&mut packed)?);
            }
        } else {
            return Err(WireError::WireType {
                found: wire,
                expected: T::WIRE,
            });
        }
        Ok(())
    }
}

/// Reads a nested message's bytes (its length prefix read by the caller's field).
pub fn read_nested<T: Message>(r: &mut Reader<'_>) -> Result<T, WireError> {
    decode(r.delimited()?)
}

/// Declares a message type (public fields) deriving the SDK's `Encode`, and its reader, with
/// the field numbers the derive gives: declaration order, from 1.
macro_rules! message {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $($(#[$field_meta:meta])* $field:ident: $ty:ty,)*
        }
    ) => {
        $(#[$meta])*
        #[derive(foxglove::Encode, Debug, Clone, Default, PartialEq)]
        pub struct $name {
            $($(#[$field_meta])* pub $field: $ty,)*
        }

        impl $crate::recording::wire::Message for $name {
            fn merge_field(
                &mut self,
                number: u32,
                wire: u32,
                r: &mut $crate::recording::wire::Reader<'_>,
            ) -> Result<(), $crate::recording::wire::WireError> {
                let mut next = 0u32;
                $(
                    next += 1;
                    if number == next {
                        return $crate::recording::wire::Field::merge(&mut self.$field, wire, r);
                    }
                )*
                let _ = next;
                r.skip(wire)
            }
        }

        impl $crate::recording::wire::Field for $name {
            const WIRE: u32 = 2;
            fn read(
                r: &mut $crate::recording::wire::Reader<'_>,
            ) -> Result<Self, $crate::recording::wire::WireError> {
                $crate::recording::wire::read_nested(r)
            }
        }
    };
}

/// Declares an enum without data deriving the SDK's `Encode` (values: declaration order, from
/// 0), and its reader.
macro_rules! enumeration {
    (
        $(#[$meta:meta])*
        pub enum $name:ident { $first:ident, $($variant:ident,)* }
    ) => {
        $(#[$meta])*
        #[derive(foxglove::Encode, Debug, Clone, Copy, Default, PartialEq, Eq)]
        pub enum $name {
            #[default]
            $first,
            $($variant,)*
        }

        impl $crate::recording::wire::Field for $name {
            const WIRE: u32 = 0;
            fn read(
                r: &mut $crate::recording::wire::Reader<'_>,
            ) -> Result<Self, $crate::recording::wire::WireError> {
                let value = <u64 as $crate::recording::wire::Field>::read(r)?;
                [Self::$first, $(Self::$variant,)*]
                    .get(value as usize)
                    .copied()
                    .ok_or($crate::recording::wire::WireError::OutOfRange {
                        value,
                        what: stringify!($name),
                    })
            }
        }
    };
}

pub(super) use {enumeration, message};

/// The derive's schema of `T`, as standard protobuf readers accept it. The reference reader's
/// protobuf library refuses the derive's own in two places, mended here, nothing else changed:
/// - every field that is not repeated is labelled `required`, which proto3 (the syntax the
///   derive declares) forbids: such fields become plain proto3 fields;
/// - a type used both as a field and inside a `Vec` (Estimate's poses) is nested twice under
///   the same name: the copies (identical) are dropped.
pub fn proto3_schema<T: foxglove::Encode>() -> Schema {
    let schema = T::get_schema().expect("the Encode derive gives every type a schema");
    let mut set = FileDescriptorSet::decode(&*schema.data)
        .expect("the Encode derive writes a valid FileDescriptorSet");
    for file in &mut set.file {
        for message in &mut file.message_type {
            standardise(message);
        }
    }
    Schema::new(schema.name, schema.encoding, set.encode_to_vec())
}

fn standardise(message: &mut DescriptorProto) {
    for field in &mut message.field {
        if field.label == Some(Label::Required as i32) {
            field.label = Some(Label::Optional as i32);
        }
    }
    let mut seen = std::collections::HashSet::new();
    message
        .nested_type
        .retain(|n| seen.insert(n.name().to_string()));
    let mut seen = std::collections::HashSet::new();
    message
        .enum_type
        .retain(|e| seen.insert(e.name().to_string()));
    for nested in &mut message.nested_type {
        standardise(nested);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::proto::{AgentStatus, Estimate, LookKind, Pose2, WorldState};
    use foxglove::Encode;

    fn encoded<T: Encode>(message: &T) -> Vec<u8> {
        let mut buf = Vec::new();
        message.encode(&mut buf).unwrap();
        buf
    }

    fn varint(mut value: u64, out: &mut Vec<u8>) {
        while value >= 0x80 {
            out.push((value as u8) | 0x80);
            value >>= 7;
        }
        out.push(value as u8);
    }

    fn status() -> AgentStatus {
        AgentStatus {
            robot_id: 7,
            mode: 3,
            left_neighbour: i32::MIN,
            right_neighbour: -1,
            margin_left: -0.0,
            winding_margin: f64::MIN_POSITIVE,
            alive_view: vec![1, 0, 1],
            mode_name: "GoToGoal".into(),
            ..AgentStatus::default()
        }
    }

    #[test]
    fn a_derived_message_reads_back_equal_with_signed_and_repeated_fields() {
        let status = status();
        assert_eq!(decode::<AgentStatus>(&encoded(&status)), Ok(status));
        let world = WorldState {
            tick: u64::MAX,
            robot_count: 2,
            robots: vec![Default::default(); 2],
            ..WorldState::default()
        };
        assert_eq!(decode::<WorldState>(&encoded(&world)), Ok(world));
    }

    #[test]
    fn a_packed_repeated_field_reads_as_the_unpacked_one_does() {
        // AgentStatus field 15, alive_view: [1, 0, 1] packed in one length-delimited record.
        let mut bytes = Vec::new();
        varint(15 << 3 | u64::from(LEN), &mut bytes);
        bytes.extend([3, 1, 0, 1]);
        let read = decode::<AgentStatus>(&bytes).unwrap();
        assert_eq!(read.alive_view, [1, 0, 1]);
    }

    #[test]
    fn fields_this_reader_does_not_know_are_skipped() {
        let pose = Pose2 {
            x: 1.5,
            y: -2.0,
            theta: 0.25,
        };
        let mut bytes = Vec::new();
        varint(99 << 3 | u64::from(VARINT), &mut bytes);
        varint(12345, &mut bytes);
        varint(98 << 3 | u64::from(LEN), &mut bytes);
        bytes.extend([2, 0xff, 0xff]);
        bytes.extend(encoded(&pose));
        assert_eq!(decode::<Pose2>(&bytes), Ok(pose));
    }

    /// (A cut between two fields leaves a valid shorter message: protobuf has no end marker;
    /// MCAP's record lengths and chunk checksums catch that one.)
    #[test]
    fn a_message_cut_inside_a_field_is_refused_not_read_short() {
        let bytes = encoded(&status());
        // Inside the first field (sequence: key, then its varint) and inside the last
        // (mode_name: its length says 8 bytes).
        for cut in [1, bytes.len() - 1] {
            assert_eq!(
                decode::<AgentStatus>(&bytes[..cut]),
                Err(WireError::Truncated),
                "cut at {cut}"
            );
        }
    }

    #[test]
    fn values_that_do_not_fit_their_field_are_refused() {
        // AgentStatus field 6, mode: a u8.
        let mut bytes = Vec::new();
        varint(6 << 3 | u64::from(VARINT), &mut bytes);
        varint(300, &mut bytes);
        assert_eq!(
            decode::<AgentStatus>(&bytes),
            Err(WireError::OutOfRange {
                value: 300,
                what: "u8"
            })
        );
        // Field 1, sequence, sent as a double.
        let mut bytes = Vec::new();
        varint(1 << 3 | u64::from(FIXED64), &mut bytes);
        bytes.extend([0; 8]);
        assert_eq!(
            decode::<AgentStatus>(&bytes),
            Err(WireError::WireType {
                found: FIXED64,
                expected: VARINT
            })
        );
        assert_eq!(
            <LookKind as Field>::read(&mut Reader(&[3])),
            Err(WireError::OutOfRange {
                value: 3,
                what: "LookKind"
            })
        );
    }

    #[test]
    fn the_derived_schemas_declare_no_required_field_and_keep_their_names() {
        let schema = proto3_schema::<AgentStatus>();
        assert_eq!(schema.name, "agentstatus.AgentStatus");
        assert_eq!(schema.encoding, "protobuf");
        let set = FileDescriptorSet::decode(&*schema.data).unwrap();
        fn fields(m: &DescriptorProto, out: &mut Vec<(String, i32)>) {
            out.extend(
                m.field
                    .iter()
                    .map(|f| (f.name().to_string(), f.label.unwrap_or_default())),
            );
            m.nested_type.iter().for_each(|n| fields(n, out));
        }
        let mut all = Vec::new();
        fields(&set.file[0].message_type[0], &mut all);
        let names: Vec<&str> = all.iter().take(3).map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["sequence", "stamp_ns", "estimate_sequence"]);
        assert!(all.len() > 16, "the nested LoopStats' fields too: {all:?}");
        assert!(
            all.iter().all(|(_, l)| *l != Label::Required as i32),
            "{all:?}"
        );
        // Estimate holds poses as fields and in a Vec: the derive nests Pose2 twice.
        let nested = |schema: Schema| -> Vec<String> {
            let set = FileDescriptorSet::decode(&*schema.data).unwrap();
            let message = &set.file[0].message_type[0];
            message
                .nested_type
                .iter()
                .map(|n| n.name().to_string())
                .collect()
        };
        assert_eq!(nested(Estimate::get_schema().unwrap()), ["Pose2", "Pose2"]);
        assert_eq!(nested(proto3_schema::<Estimate>()), ["Pose2"]);
        // The derive's own schema is the one made standard here.
        let derived = FileDescriptorSet::decode(&*AgentStatus::get_schema().unwrap().data).unwrap();
        let mut labels = Vec::new();
        fields(&derived.file[0].message_type[0], &mut labels);
        assert_eq!(
            labels.iter().map(|(n, _)| n).collect::<Vec<_>>(),
            all.iter().map(|(n, _)| n).collect::<Vec<_>>()
        );
    }
}
