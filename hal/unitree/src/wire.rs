//! One field walk, four byte formats.
//!
//! Each message lists its fields once ([`crate::messages`]), as calls on a [`Cursor`]. The cursor
//! reads or writes them in one of three layouts:
//!
//! * [`Layout::C`]: the little-endian C struct with natural alignment and zero padding (812 bytes
//!   for `LowCmd_`, 1180 for `LowState_`): what the CRC is computed over, and the reference bytes
//!   of the test vectors. Nested structs are aligned to their largest member and padded to it.
//! * [`Layout::Xcdr1`]: the DDS payload as Cyclone DDS writes these `@final` types by default
//!   (encapsulation CDR_LE / CDR_BE): every primitive aligned to its size from the payload start,
//!   nested structs not aligned at all. So the wire differs from the C layout (`LowCmd_` is 808
//!   bytes on the wire: `motor_cmd[0].mode` sits at 22, not 24).
//! * [`Layout::Xcdr2`]: XCDR2 for `@final` types (encapsulation 0x0006 / 0x0007): alignment capped
//!   at 4 and a 4-byte DHEADER (the array's byte length) before each array of structs. Read only:
//!   this backend writes XCDR1, which every Cyclone DDS version reads.
//!
//! Strings and `sequence<octet>` (the request/response types of Unitree's API services,
//! [`crate::motion_switcher`]) are the same in XCDR1 and XCDR2: a `u32` length, then the bytes.
//!
//! Errors name the type, the field and the byte offset. Nothing here allocates, except reading a
//! string or a sequence (into the caller's `String` / `Vec`), which the real-time messages have
//! none of.

/// What is wrong with a message's bytes.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// The bytes end before the field.
    #[error("{type_name}: data ends at byte {len} reading `{field}` at byte {offset}")]
    Truncated {
        /// The DDS type.
        type_name: &'static str,
        /// The field being read or written.
        field: &'static str,
        /// Where it starts.
        offset: usize,
        /// How many bytes there were.
        len: usize,
    },
    /// More bytes than the type holds (beyond CDR's final padding).
    #[error("{type_name}: {len} bytes, the type ends at byte {expected}")]
    TrailingBytes {
        /// The DDS type.
        type_name: &'static str,
        /// Bytes given.
        len: usize,
        /// Where the type ends.
        expected: usize,
    },
    /// A DDS encapsulation this decoder does not read.
    #[error(
        "{type_name}: encapsulation {id:#06x} not supported (XCDR1 0x0000/0x0001, XCDR2 0x0006/0x0007)"
    )]
    Encapsulation {
        /// The DDS type.
        type_name: &'static str,
        /// The representation identifier.
        id: u16,
    },
    /// A CDR string without its terminating NUL, or not UTF-8.
    #[error("{type_name}: string `{field}` at byte {offset} is {reason}")]
    String {
        /// The DDS type.
        type_name: &'static str,
        /// The field.
        field: &'static str,
        /// Where its bytes start.
        offset: usize,
        /// What is wrong.
        reason: &'static str,
    },
    /// An XCDR2 array header that does not match the fixed array.
    #[error("{type_name}: DHEADER of `{field}` at byte {offset} is {found}, expected {expected}")]
    ArrayHeader {
        /// The DDS type.
        type_name: &'static str,
        /// The array.
        field: &'static str,
        /// Where the header is.
        offset: usize,
        /// What it says.
        found: u32,
        /// The array's byte length.
        expected: u32,
    },
}

/// The byte layouts (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// The C struct.
    C,
    /// XCDR1 (plain CDR).
    Xcdr1,
    /// XCDR2, `@final` types.
    Xcdr2,
}

/// A DDS payload encoding: layout and byte order, from the encapsulation identifier.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Encoding {
    /// The layout.
    pub layout: Layout,
    /// Big-endian data.
    pub big_endian: bool,
}

impl Encoding {
    /// What this backend writes: XCDR1 little-endian (identifier 0x0001).
    pub const XCDR1_LE: Self = Self {
        layout: Layout::Xcdr1,
        big_endian: false,
    };

    /// The C struct (little-endian).
    pub const C: Self = Self {
        layout: Layout::C,
        big_endian: false,
    };

    /// The encoding of representation identifier `id` (RTPS 10.5, DDS-XTypes 7.6.3.1.2).
    pub fn from_identifier(type_name: &'static str, id: u16) -> Result<Self, WireError> {
        let (layout, big_endian) = match id {
            0x0000 => (Layout::Xcdr1, true),
            0x0001 => (Layout::Xcdr1, false),
            0x0006 => (Layout::Xcdr2, true),
            0x0007 => (Layout::Xcdr2, false),
            _ => return Err(WireError::Encapsulation { type_name, id }),
        };
        Ok(Self { layout, big_endian })
    }
}

enum Bytes<'a> {
    Read(&'a [u8]),
    Write(&'a mut [u8]),
}

/// Reads or writes fields in order (see the module docs).
pub struct Cursor<'a> {
    bytes: Bytes<'a>,
    pos: usize,
    encoding: Encoding,
    type_name: &'static str,
}

macro_rules! primitive {
    ($name:ident, $t:ty) => {
        #[doc = concat!("Read or write one `", stringify!($t), "`.")]
        pub fn $name(&mut self, field: &'static str, value: &mut $t) -> Result<(), WireError> {
            const N: usize = core::mem::size_of::<$t>();
            self.align(field, N)?;
            let big = self.encoding.big_endian;
            let at = self.pos;
            let slot = self.slot(field, N)?;
            match slot {
                Slot::Read(b) => {
                    let raw: [u8; N] = b.try_into().unwrap_or([0; N]);
                    *value = if big {
                        <$t>::from_be_bytes(raw)
                    } else {
                        <$t>::from_le_bytes(raw)
                    };
                }
                Slot::Write(b) => b.copy_from_slice(&if big {
                    value.to_be_bytes()
                } else {
                    value.to_le_bytes()
                }),
            }
            debug_assert_eq!(self.pos, at + N);
            Ok(())
        }
    };
}

enum Slot<'s> {
    Read(&'s [u8]),
    Write(&'s mut [u8]),
}

impl<'a> Cursor<'a> {
    /// A cursor reading `bytes` in `encoding`.
    pub fn reader(type_name: &'static str, bytes: &'a [u8], encoding: Encoding) -> Self {
        Self {
            bytes: Bytes::Read(bytes),
            pos: 0,
            encoding,
            type_name,
        }
    }

    /// A cursor writing into `bytes` in `encoding` (padding written as zero).
    pub fn writer(type_name: &'static str, bytes: &'a mut [u8], encoding: Encoding) -> Self {
        Self {
            bytes: Bytes::Write(bytes),
            pos: 0,
            encoding,
            type_name,
        }
    }

    /// Bytes consumed or produced so far.
    pub fn position(&self) -> usize {
        self.pos
    }

    fn len(&self) -> usize {
        match &self.bytes {
            Bytes::Read(b) => b.len(),
            Bytes::Write(b) => b.len(),
        }
    }

    /// The next `n` bytes, advancing past them.
    fn slot(&mut self, field: &'static str, n: usize) -> Result<Slot<'_>, WireError> {
        let (at, len) = (self.pos, self.len());
        if at + n > len {
            return Err(WireError::Truncated {
                type_name: self.type_name,
                field,
                offset: at,
                len,
            });
        }
        self.pos += n;
        Ok(match &mut self.bytes {
            Bytes::Read(b) => Slot::Read(&b[at..at + n]),
            Bytes::Write(b) => Slot::Write(&mut b[at..at + n]),
        })
    }

    /// Skip to a multiple of `n` (zeroing the padding when writing).
    fn pad_to(&mut self, field: &'static str, n: usize) -> Result<(), WireError> {
        let pad = (n - self.pos % n) % n;
        if pad > 0
            && let Slot::Write(b) = self.slot(field, pad)?
        {
            b.fill(0);
        }
        Ok(())
    }

    fn align(&mut self, field: &'static str, size: usize) -> Result<(), WireError> {
        let n = match self.encoding.layout {
            Layout::C | Layout::Xcdr1 => size,
            Layout::Xcdr2 => size.min(4),
        };
        self.pad_to(field, n)
    }

    primitive!(u8, u8);
    primitive!(u16, u16);
    primitive!(i16, i16);
    primitive!(u32, u32);
    primitive!(i32, i32);
    primitive!(f32, f32);
    primitive!(i64, i64);

    /// Read or write one `boolean` (one byte, 0 or 1).
    pub fn bool(&mut self, field: &'static str, value: &mut bool) -> Result<(), WireError> {
        let mut byte = u8::from(*value);
        self.u8(field, &mut byte)?;
        *value = byte != 0;
        Ok(())
    }

    /// Read or write a `sequence<octet>`: its `u32` count, then the bytes.
    pub fn octets(&mut self, field: &'static str, value: &mut Vec<u8>) -> Result<(), WireError> {
        let mut count = value.len() as u32;
        self.u32(field, &mut count)?;
        match self.slot(field, count as usize)? {
            Slot::Read(b) => {
                value.clear();
                value.extend_from_slice(b);
            }
            Slot::Write(b) => b.copy_from_slice(value),
        }
        Ok(())
    }

    /// Read or write a `string`: its `u32` length counting the terminating NUL, the UTF-8
    /// bytes, the NUL.
    pub fn string(&mut self, field: &'static str, value: &mut String) -> Result<(), WireError> {
        let mut length = value.len() as u32 + 1;
        self.u32(field, &mut length)?;
        let (type_name, offset) = (self.type_name, self.pos);
        let bad = |reason| WireError::String {
            type_name,
            field,
            offset,
            reason,
        };
        match self.slot(field, length as usize)? {
            Slot::Read(b) => {
                let Some((&0, text)) = b.split_last() else {
                    return Err(bad("not NUL-terminated"));
                };
                *value = std::str::from_utf8(text)
                    .map_err(|_| bad("not UTF-8"))?
                    .to_string();
            }
            Slot::Write(b) => {
                let (nul, text) = b.split_last_mut().ok_or(bad("empty"))?;
                text.copy_from_slice(value.as_bytes());
                *nul = 0;
            }
        }
        Ok(())
    }

    /// A nested struct whose largest member has `align` bytes starts (C: aligned to it).
    pub fn open(&mut self, field: &'static str, align: usize) -> Result<(), WireError> {
        match self.encoding.layout {
            Layout::C => self.pad_to(field, align),
            Layout::Xcdr1 | Layout::Xcdr2 => Ok(()),
        }
    }

    /// A nested struct ends (C: padded to its alignment).
    pub fn close(&mut self, field: &'static str, align: usize) -> Result<(), WireError> {
        self.open(field, align)
    }

    /// An array of `count` structs of `element_len` bytes each (their XCDR2 size) follows:
    /// XCDR2 has a DHEADER with the array's byte length there.
    pub fn struct_array(
        &mut self,
        field: &'static str,
        count: usize,
        element_len: usize,
    ) -> Result<(), WireError> {
        if self.encoding.layout != Layout::Xcdr2 {
            return Ok(());
        }
        let expected = (count * element_len) as u32;
        self.pad_to(field, 4)?;
        let offset = self.pos;
        let mut found = expected;
        self.u32(field, &mut found)?;
        if found != expected {
            return Err(WireError::ArrayHeader {
                type_name: self.type_name,
                field,
                offset,
                found,
                expected,
            });
        }
        Ok(())
    }

    /// After the last field: the C layout pads the struct to `align`; a reader accepts at most
    /// CDR's final padding to 4 bytes after the data and nothing more.
    pub fn finish(&mut self, align: usize) -> Result<usize, WireError> {
        if self.encoding.layout == Layout::C {
            self.pad_to("(struct padding)", align)?;
        }
        let end = self.pos;
        if let Bytes::Read(b) = &self.bytes {
            let slack = if self.encoding.layout == Layout::C {
                0
            } else {
                3
            };
            if b.len() > end + slack {
                return Err(WireError::TrailingBytes {
                    type_name: self.type_name,
                    len: b.len(),
                    expected: end,
                });
            }
        }
        Ok(end)
    }
}
