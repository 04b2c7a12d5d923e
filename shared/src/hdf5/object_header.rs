//! Object headers (versions 1 and 2) and their continuation blocks.

use std::collections::VecDeque;

use super::checksum::verify;
use super::cursor::{Cursor, FileCtx};
use super::error::{Result, corrupt, limit, unsupported};

const WHAT: &str = "object header";
/// Continuation blocks one header may have; real files use a handful.
const MAX_BLOCKS: usize = 1024;
/// Messages one header may have, continuation blocks included.
const MAX_MESSAGES: usize = 65_536;

pub(crate) const MSG_NIL: u16 = 0x00;
pub(crate) const MSG_DATASPACE: u16 = 0x01;
pub(crate) const MSG_LINK_INFO: u16 = 0x02;
pub(crate) const MSG_DATATYPE: u16 = 0x03;
pub(crate) const MSG_GROUP_INFO: u16 = 0x0a;
pub(crate) const MSG_LINK: u16 = 0x06;
pub(crate) const MSG_LAYOUT: u16 = 0x08;
pub(crate) const MSG_FILTERS: u16 = 0x0b;
pub(crate) const MSG_CONTINUATION: u16 = 0x10;
pub(crate) const MSG_SYMBOL_TABLE: u16 = 0x11;

/// Message flag: the body is a reference to a shared message.
const FLAG_SHARED: u8 = 0x02;

/// One header message: its type and where its body lies in the file.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Message {
    pub kind: u16,
    pub flags: u8,
    /// Absolute offset of the message body.
    pub offset: u64,
    pub len: u64,
}

impl Message {
    /// A cursor over the message body; reads past it name `what`.
    pub fn body<'a>(&self, ctx: &FileCtx<'a>, what: &'static str) -> Result<Cursor<'a>> {
        if self.flags & FLAG_SHARED != 0 {
            return Err(unsupported(what, self.offset, "a shared (committed) message"));
        }
        ctx.region(self.offset, self.len, what)
    }
}

/// The decoded message list of one object.
#[derive(Clone, Debug)]
pub(crate) struct ObjectHeader {
    pub addr: u64,
    pub messages: Vec<Message>,
}

impl ObjectHeader {
    pub fn find(&self, kind: u16) -> Option<&Message> {
        self.messages.iter().find(|m| m.kind == kind)
    }

    pub fn has(&self, kind: u16) -> bool {
        self.find(kind).is_some()
    }

    pub fn all(&self, kind: u16) -> impl Iterator<Item = &Message> {
        self.messages.iter().filter(move |m| m.kind == kind)
    }
}

/// Reads the object header at absolute offset `addr`.
pub(crate) fn read(ctx: &FileCtx<'_>, addr: u64) -> Result<ObjectHeader> {
    let head = ctx.bytes(addr, 4)?;
    let mut header = ObjectHeader {
        addr,
        messages: Vec::new(),
    };
    if head == b"OHDR" {
        read_v2(ctx, addr, &mut header)?;
    } else {
        read_v1(ctx, addr, &mut header)?;
    }
    Ok(header)
}

/// Continuation blocks, read in the order they are found, with loop
/// detection.
struct Blocks {
    pending: VecDeque<(u64, u64)>,
    seen: Vec<u64>,
    header: u64,
}

impl Blocks {
    fn push(&mut self, msg_at: u64, block: (u64, u64)) -> Result<()> {
        if self.seen.contains(&block.0) {
            return Err(corrupt(
                WHAT,
                self.header,
                format!(
                    "continuation message at {msg_at:#x} points back to block {:#x}",
                    block.0
                ),
            ));
        }
        if self.seen.len() >= MAX_BLOCKS {
            return Err(limit(
                WHAT,
                self.header,
                format!("more than {MAX_BLOCKS} continuation blocks"),
            ));
        }
        self.seen.push(block.0);
        self.pending.push_back(block);
        Ok(())
    }
}

fn continuation(ctx: &FileCtx<'_>, msg: &Message) -> Result<(u64, u64)> {
    let mut c = ctx.region(msg.offset, msg.len, "continuation message")?;
    let addr = c.required_addr("continuation block")?;
    let len = c.length()?;
    Ok((addr, len))
}

fn push_message(
    header: &mut ObjectHeader,
    blocks: &mut Blocks,
    ctx: &FileCtx<'_>,
    msg: Message,
) -> Result<()> {
    if header.messages.len() >= MAX_MESSAGES {
        return Err(limit(
            WHAT,
            header.addr,
            format!("more than {MAX_MESSAGES} messages"),
        ));
    }
    if msg.kind == MSG_CONTINUATION {
        let block = continuation(ctx, &msg)?;
        blocks.push(msg.offset, block)?;
    }
    header.messages.push(msg);
    Ok(())
}

fn read_v1(ctx: &FileCtx<'_>, addr: u64, header: &mut ObjectHeader) -> Result<()> {
    let mut c = ctx.region(addr, 16, WHAT)?;
    let version = c.u8()?;
    if version != 1 {
        return Err(corrupt(WHAT, addr, format!("unknown version {version}")));
    }
    c.skip(1)?;
    let count = usize::from(c.u16()?);
    let _refcount = c.u32()?;
    let size = u64::from(c.u32()?);
    let mut blocks = Blocks {
        pending: VecDeque::from([(addr + 16, size)]),
        seen: vec![addr],
        header: addr,
    };
    while let Some((start, len)) = blocks.pending.pop_front() {
        let mut c = ctx.region(start, len, WHAT)?;
        while c.remaining() >= 8 && header.messages.len() < count {
            let kind = c.u16()?;
            let size = c.u16()?;
            let flags = c.u8()?;
            c.skip(3)?;
            let offset = c.pos();
            c.skip(usize::from(size))?;
            let msg = Message {
                kind,
                flags,
                offset,
                len: u64::from(size),
            };
            push_message(header, &mut blocks, ctx, msg)?;
        }
    }
    Ok(())
}

fn read_v2(ctx: &FileCtx<'_>, addr: u64, header: &mut ObjectHeader) -> Result<()> {
    let mut c = ctx.cursor(addr, WHAT)?;
    c.skip(4)?;
    let version = c.u8()?;
    if version != 2 {
        return Err(corrupt(WHAT, addr, format!("unknown version {version}")));
    }
    let flags = c.u8()?;
    if flags & 0x20 != 0 {
        c.skip(16)?; // access, modification, change and birth times
    }
    if flags & 0x10 != 0 {
        c.skip(4)?; // attribute phase-change values
    }
    let size_len = 1usize << (flags & 0x03);
    let chunk0 = c.uint(size_len)?;
    let track_order = flags & 0x04 != 0;
    let first = (c.pos(), chunk0);
    let mut blocks = Blocks {
        pending: VecDeque::new(),
        seen: vec![addr],
        header: addr,
    };
    read_v2_messages(ctx, addr, first, track_order, header, &mut blocks)?;
    while let Some((start, len)) = blocks.pending.pop_front() {
        // A continuation block is "OCHK", messages, then a checksum.
        let body_len = len.checked_sub(8).ok_or_else(|| {
            corrupt(
                WHAT,
                start,
                format!("continuation block of {len} bytes is too small"),
            )
        })?;
        let mut c = ctx.region(start, len, "object header continuation block")?;
        c.signature(b"OCHK")?;
        read_v2_messages(
            ctx,
            start,
            (start + 4, body_len),
            track_order,
            header,
            &mut blocks,
        )?;
    }
    Ok(())
}

/// Reads the messages of one v2 chunk and checks the checksum after them;
/// `block_start` is where the checksummed bytes begin.
fn read_v2_messages(
    ctx: &FileCtx<'_>,
    block_start: u64,
    (start, len): (u64, u64),
    track_order: bool,
    header: &mut ObjectHeader,
    blocks: &mut Blocks,
) -> Result<()> {
    let msg_header = if track_order { 6 } else { 4 };
    let mut c = ctx.region(start, len, WHAT)?;
    // The checksum comes first: it rejects most corruption before any of
    // the messages are trusted.
    let end = start
        .checked_add(len)
        .ok_or_else(|| corrupt(WHAT, start, "chunk size overflows"))?;
    verify(ctx, WHAT, block_start, end - block_start)?;
    while c.remaining() >= msg_header {
        let kind = u16::from(c.u8()?);
        let size = c.u16()?;
        let flags = c.u8()?;
        if track_order {
            c.skip(2)?;
        }
        let offset = c.pos();
        c.skip(usize::from(size))?;
        if kind == MSG_NIL {
            continue;
        }
        let msg = Message {
            kind,
            flags,
            offset,
            len: u64::from(size),
        };
        push_message(header, blocks, ctx, msg)?;
    }
    Ok(())
}
