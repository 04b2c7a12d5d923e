//! The datatype message and the public [`DataType`].

use std::fmt;

use super::cursor::Cursor;
use super::error::{Result, unsupported};

/// Nesting of datatypes (enum or variable-length base types) allowed.
const MAX_DEPTH: u32 = 8;

/// Byte order of a numeric type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ByteOrder {
    /// Least significant byte first.
    Little,
    /// Most significant byte first.
    Big,
}

/// How a string is padded to its storage size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StringPadding {
    /// Ends at the first NUL.
    NullTerminate,
    /// Padded with NULs.
    NullPad,
    /// Padded with spaces.
    SpacePad,
}

/// Character set of a string.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CharSet {
    /// US-ASCII.
    Ascii,
    /// UTF-8.
    Utf8,
}

/// The element type of a dataset.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum DataType {
    /// Two's-complement or unsigned integer of 1, 2, 4 or 8 bytes.
    Integer {
        /// Bytes per element.
        size: usize,
        /// Two's complement when true.
        signed: bool,
        /// Byte order.
        order: ByteOrder,
    },
    /// IEEE 754 binary16, binary32 or binary64.
    Float {
        /// Bytes per element.
        size: usize,
        /// Byte order.
        order: ByteOrder,
    },
    /// Fixed-length string.
    FixedString {
        /// Bytes per element.
        size: usize,
        /// Padding rule.
        padding: StringPadding,
        /// Character set.
        charset: CharSet,
    },
    /// Variable-length string stored in the global heap.
    VarString {
        /// Bytes of the heap reference stored for each element.
        size: usize,
        /// Padding rule.
        padding: StringPadding,
        /// Character set.
        charset: CharSet,
    },
    /// Uninterpreted bytes (numpy `np.void`).
    Opaque {
        /// Bytes per element.
        size: usize,
        /// The type's ASCII tag, often empty.
        tag: String,
    },
    /// Enumeration over an integer base type (numpy `bool` is one).
    Enum {
        /// The integer type the values are stored as.
        base: Box<DataType>,
    },
    /// A type this reader can describe but not convert.
    Other {
        /// HDF5 datatype class number.
        class: u8,
        /// Bytes per element.
        size: usize,
    },
}

impl DataType {
    /// Bytes each element takes in the file (for variable-length strings,
    /// the size of the global heap reference).
    #[must_use]
    pub fn element_size(&self) -> usize {
        match self {
            DataType::Integer { size, .. }
            | DataType::Float { size, .. }
            | DataType::FixedString { size, .. }
            | DataType::Opaque { size, .. }
            | DataType::VarString { size, .. }
            | DataType::Other { size, .. } => *size,
            DataType::Enum { base } => base.element_size(),
        }
    }
}

fn class_name(class: u8) -> &'static str {
    match class {
        0 => "fixed-point",
        1 => "floating point",
        2 => "time",
        3 => "string",
        4 => "bitfield",
        5 => "opaque",
        6 => "compound",
        7 => "reference",
        8 => "enum",
        9 => "variable-length sequence",
        10 => "array",
        11 => "complex",
        _ => "unknown class",
    }
}

impl fmt::Display for DataType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let order = |o: &ByteOrder| match o {
            ByteOrder::Little => "little-endian",
            ByteOrder::Big => "big-endian",
        };
        match self {
            DataType::Integer {
                size,
                signed,
                order: o,
            } => {
                let sign = if *signed { "signed" } else { "unsigned" };
                write!(f, "{}-bit {} {sign} integer", size * 8, order(o))
            }
            DataType::Float { size, order: o } => {
                write!(f, "{}-bit {} floating point", size * 8, order(o))
            }
            DataType::FixedString { size, .. } => write!(f, "fixed-length string ({size} bytes)"),
            DataType::VarString { .. } => write!(f, "variable-length string"),
            DataType::Opaque { size, .. } => write!(f, "opaque ({size} bytes)"),
            DataType::Enum { base } => write!(f, "enum over {base}"),
            DataType::Other { class, size } => write!(f, "{} ({size} bytes)", class_name(*class)),
        }
    }
}

/// Decodes a datatype message body (also used for nested base types).
pub(crate) fn parse(c: &mut Cursor<'_>, offset_size: u8) -> Result<DataType> {
    parse_nested(c, offset_size, 0)
}

fn parse_nested(c: &mut Cursor<'_>, offset_size: u8, depth: u32) -> Result<DataType> {
    let at = c.pos();
    if depth > MAX_DEPTH {
        return Err(c.corrupt(format!("datatypes nested more than {MAX_DEPTH} deep")));
    }
    let class_version = c.u8()?;
    let class = class_version & 0x0f;
    let version = class_version >> 4;
    if !(1..=5).contains(&version) {
        return Err(c.corrupt(format!("datatype at {at:#x}: unknown version {version}")));
    }
    let bits = c.array::<3>()?;
    let size_u32 = c.u32()?;
    let size = usize::try_from(size_u32).map_err(|_| c.corrupt("datatype size does not fit in memory"))?;
    if size == 0 {
        return Err(c.corrupt(format!("datatype at {at:#x} has size 0")));
    }
    let order = if bits[0] & 1 == 0 {
        ByteOrder::Little
    } else {
        ByteOrder::Big
    };
    let ty = match class {
        0 => {
            let bit_offset = c.u16()?;
            let precision = c.u16()?;
            if !matches!(size, 1 | 2 | 4 | 8) {
                return Err(unsupported(c.what(), at, format!("{size}-byte integers")));
            }
            if bit_offset != 0 || u64::from(precision) != size as u64 * 8 {
                return Err(unsupported(
                    c.what(),
                    at,
                    format!("integers with bit offset {bit_offset} and precision {precision}"),
                ));
            }
            DataType::Integer {
                size,
                signed: bits[0] & 0x08 != 0,
                order,
            }
        }
        1 => {
            if bits[0] & 0x40 != 0 {
                return Err(unsupported(
                    c.what(),
                    at,
                    "VAX or reserved floating-point byte order",
                ));
            }
            let bit_offset = c.u16()?;
            let precision = c.u16()?;
            let exp_location = c.u8()?;
            let exp_size = c.u8()?;
            let mantissa_location = c.u8()?;
            let mantissa_size = c.u8()?;
            let bias = c.u32()?;
            let ieee = match size {
                2 => (10, 5, 10, 15),
                4 => (23, 8, 23, 127),
                8 => (52, 11, 52, 1023),
                _ => (0, 0, 0, 0),
            };
            let layout = (exp_location, exp_size, mantissa_size, bias);
            if ieee.1 == 0
                || bit_offset != 0
                || u64::from(precision) != (size as u64).saturating_mul(8)
                || mantissa_location != 0
                || layout != ieee
            {
                return Err(unsupported(
                    c.what(),
                    at,
                    format!("a {size}-byte floating-point layout that is not IEEE 754"),
                ));
            }
            DataType::Float { size, order }
        }
        3 => DataType::FixedString {
            size,
            padding: padding(bits[0] & 0x0f),
            charset: charset(bits[0] >> 4),
        },
        5 => {
            let tag_len = usize::from(bits[0]);
            let tag = c.take(tag_len.min(c.remaining()))?;
            let tag = tag.split(|&b| b == 0).next().unwrap_or_default();
            DataType::Opaque {
                size,
                tag: String::from_utf8_lossy(tag).into_owned(),
            }
        }
        8 => {
            let base = parse_nested(c, offset_size, depth + 1)?;
            if base.element_size() != size {
                return Err(c.corrupt(format!(
                    "enum datatype at {at:#x} has size {size}, its base type {}",
                    base.element_size()
                )));
            }
            match base {
                DataType::Integer { .. } => DataType::Enum { base: Box::new(base) },
                _ => DataType::Other { class, size },
            }
        }
        9 => {
            let min_size = 8 + usize::from(offset_size);
            if size < min_size {
                return Err(c.corrupt(format!(
                    "variable-length datatype at {at:#x} has size {size}, needs at least {min_size}"
                )));
            }
            if bits[0] & 0x0f == 1 {
                // The base type of a string is always a 1-byte character;
                // parse it only to validate the nesting.
                parse_nested(c, offset_size, depth + 1)?;
                DataType::VarString {
                    size,
                    padding: padding(bits[0] >> 4),
                    charset: charset(bits[1] & 0x0f),
                }
            } else {
                DataType::Other { class, size }
            }
        }
        2 | 4 | 6 | 7 | 10 | 11 => DataType::Other { class, size },
        other => return Err(c.corrupt(format!("datatype at {at:#x}: unknown class {other}"))),
    };
    Ok(ty)
}

fn padding(bits: u8) -> StringPadding {
    match bits {
        0 => StringPadding::NullTerminate,
        2 => StringPadding::SpacePad,
        // 1 is null padding; reserved values are read the same way.
        _ => StringPadding::NullPad,
    }
}

fn charset(bits: u8) -> CharSet {
    if bits == 1 { CharSet::Utf8 } else { CharSet::Ascii }
}
