//! Big-endian lcm-gen encoding of fixed-size messages into caller buffers.
//!
//! A message type is declared once with [`lcm_message!`](crate::lcm_message): the Rust struct,
//! its lcm-gen definition (hence its fingerprint), its encoded length and its encoder and
//! decoder all come from that one field list. Nothing here allocates.

use super::LcmError;
use super::fingerprint::Dim;

/// A primitive lcm type with a fixed big-endian size.
pub trait WirePrimitive: Copy {
    /// The lcm type name hashed into the fingerprint (`double`, `int64_t`, …).
    const LCM_TYPE: &'static str;
    /// Encoded size, bytes.
    const SIZE: usize;
    /// Write big-endian into `out` (exactly `SIZE` bytes).
    fn write_be(self, out: &mut [u8]);
    /// Read from `input` (exactly `SIZE` bytes); `None` when the bytes are not a valid value.
    fn read_be(input: &[u8]) -> Option<Self>;
}

macro_rules! numeric_primitive {
    ($($t:ty => $name:literal),* $(,)?) => {$(
        impl WirePrimitive for $t {
            const LCM_TYPE: &'static str = $name;
            const SIZE: usize = core::mem::size_of::<$t>();
            fn write_be(self, out: &mut [u8]) {
                out.copy_from_slice(&self.to_be_bytes());
            }
            fn read_be(input: &[u8]) -> Option<Self> {
                let mut raw = [0u8; core::mem::size_of::<$t>()];
                raw.copy_from_slice(input);
                Some(<$t>::from_be_bytes(raw))
            }
        }
    )*};
}

numeric_primitive! {
    i8 => "int8_t",
    i16 => "int16_t",
    i32 => "int32_t",
    i64 => "int64_t",
    u8 => "byte",
    f32 => "float",
    f64 => "double",
}

impl WirePrimitive for bool {
    const LCM_TYPE: &'static str = "boolean";
    const SIZE: usize = 1;
    fn write_be(self, out: &mut [u8]) {
        out[0] = u8::from(self);
    }
    /// Only 0 and 1 are booleans; anything else is rejected rather than guessed.
    fn read_be(input: &[u8]) -> Option<Self> {
        match input[0] {
            0 => Some(false),
            1 => Some(true),
            _ => None,
        }
    }
}

/// A message field: a primitive or a fixed-size array of primitives.
pub trait WireField: Sized + Copy {
    /// The element's lcm type name.
    const LCM_TYPE: &'static str;
    /// Array dimensions (empty for a scalar).
    const DIMS: &'static [Dim];
    /// Encoded size, bytes.
    const SIZE: usize;
    /// Append to the writer.
    fn put(&self, w: &mut Writer<'_>);
    /// Take from the reader.
    fn get(r: &mut Reader<'_>) -> Result<Self, LcmError>;
}

impl<T: WirePrimitive> WireField for T {
    const LCM_TYPE: &'static str = T::LCM_TYPE;
    const DIMS: &'static [Dim] = &[];
    const SIZE: usize = T::SIZE;
    fn put(&self, w: &mut Writer<'_>) {
        self.write_be(w.take(T::SIZE));
    }
    fn get(r: &mut Reader<'_>) -> Result<Self, LcmError> {
        r.primitive()
    }
}

impl<T: WirePrimitive, const N: usize> WireField for [T; N] {
    const LCM_TYPE: &'static str = T::LCM_TYPE;
    const DIMS: &'static [Dim] = &[Dim::Fixed(N)];
    const SIZE: usize = T::SIZE * N;
    fn put(&self, w: &mut Writer<'_>) {
        for v in self {
            v.write_be(w.take(T::SIZE));
        }
    }
    fn get(r: &mut Reader<'_>) -> Result<Self, LcmError> {
        let mut out = [r.primitive::<T>()?; N];
        for v in out.iter_mut().skip(1) {
            *v = r.primitive()?;
        }
        Ok(out)
    }
}

/// Writes fields in order into a buffer whose length the caller has checked.
pub struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl<'a> Writer<'a> {
    fn take(&mut self, n: usize) -> &mut [u8] {
        let start = self.pos;
        self.pos += n;
        &mut self.buf[start..self.pos]
    }
}

/// Reads fields in order from a buffer whose length the caller has checked; remembers the
/// offset so a bad value is reported where it is.
pub struct Reader<'a> {
    type_name: &'static str,
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn primitive<T: WirePrimitive>(&mut self) -> Result<T, LcmError> {
        let start = self.pos;
        self.pos += T::SIZE;
        T::read_be(&self.buf[start..self.pos]).ok_or(LcmError::InvalidValue {
            type_name: self.type_name,
            offset: start,
            lcm_type: T::LCM_TYPE,
        })
    }
}

/// A fixed-size lcm-gen message: fingerprint, then the fields in declaration order.
pub trait LcmMessage: Sized + Copy {
    /// The lcm type name (`pd_tau_targets_lcmt`).
    const TYPE_NAME: &'static str;
    /// The 8-byte wire fingerprint every encoded message starts with.
    const FINGERPRINT: u64;
    /// Encoded length including the fingerprint, bytes.
    const ENCODED_LEN: usize;

    /// Write the fields (after the fingerprint).
    fn encode_fields(&self, w: &mut Writer<'_>);
    /// Read the fields (after the fingerprint).
    fn decode_fields(r: &mut Reader<'_>) -> Result<Self, LcmError>;

    /// Encode into `buf`, returning the number of bytes written ([`Self::ENCODED_LEN`]).
    fn encode(&self, buf: &mut [u8]) -> Result<usize, LcmError> {
        if buf.len() < Self::ENCODED_LEN {
            return Err(LcmError::BufferTooSmall {
                type_name: Self::TYPE_NAME,
                needed: Self::ENCODED_LEN,
                available: buf.len(),
            });
        }
        let mut w = Writer {
            buf: &mut buf[..Self::ENCODED_LEN],
            pos: 0,
        };
        (Self::FINGERPRINT as i64).write_be(w.take(8));
        self.encode_fields(&mut w);
        Ok(Self::ENCODED_LEN)
    }

    /// Decode exactly one message; any other length or a foreign fingerprint is an error
    /// naming the type and the byte offset.
    fn decode(bytes: &[u8]) -> Result<Self, LcmError> {
        if bytes.len() < Self::ENCODED_LEN {
            return Err(LcmError::Truncated {
                type_name: Self::TYPE_NAME,
                offset: bytes.len(),
                expected_len: Self::ENCODED_LEN,
            });
        }
        if bytes.len() > Self::ENCODED_LEN {
            return Err(LcmError::TrailingBytes {
                type_name: Self::TYPE_NAME,
                offset: Self::ENCODED_LEN,
                actual_len: bytes.len(),
            });
        }
        let mut r = Reader {
            type_name: Self::TYPE_NAME,
            buf: bytes,
            pos: 0,
        };
        let found: i64 = r.primitive()?;
        if found as u64 != Self::FINGERPRINT {
            return Err(LcmError::Fingerprint {
                type_name: Self::TYPE_NAME,
                offset: 0,
                expected: Self::FINGERPRINT,
                found: found as u64,
            });
        }
        Self::decode_fields(&mut r)
    }
}

/// Declare a fixed-size lcm message: the struct, its [`StructDef`](super::StructDef) and its
/// [`LcmMessage`] implementation, from one list of `rust_name: Type = "lcm_name"` fields.
#[macro_export]
macro_rules! lcm_message {
    (
        $(#[$meta:meta])*
        pub struct $name:ident = $lcm_name:literal {
            $( $(#[$fmeta:meta])* pub $field:ident : $ty:ty = $wire:literal ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Default)]
        pub struct $name {
            $( $(#[$fmeta])* pub $field: $ty, )*
        }

        impl $name {
            /// The lcm-gen definition this type is encoded by (what the fingerprint hashes).
            pub const DEFINITION: $crate::StructDef = $crate::StructDef {
                name: $lcm_name,
                members: &[ $( $crate::Member {
                    name: $wire,
                    ty: $crate::MemberType::Primitive(
                        <$ty as $crate::WireField>::LCM_TYPE,
                    ),
                    dims: <$ty as $crate::WireField>::DIMS,
                } ),* ],
            };
        }

        impl $crate::LcmMessage for $name {
            const TYPE_NAME: &'static str = $lcm_name;
            const FINGERPRINT: u64 = $crate::fingerprint(&Self::DEFINITION);
            const ENCODED_LEN: usize = 8 $( + <$ty as $crate::WireField>::SIZE )*;

            fn encode_fields(&self, w: &mut $crate::Writer<'_>) {
                $( $crate::WireField::put(&self.$field, w); )*
            }

            fn decode_fields(
                r: &mut $crate::Reader<'_>,
            ) -> Result<Self, $crate::LcmError> {
                Ok(Self { $( $field: $crate::WireField::get(r)?, )* })
            }
        }
    };
}
