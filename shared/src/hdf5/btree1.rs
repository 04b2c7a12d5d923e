//! Version 1 B-trees (`TREE`): group nodes and raw-data chunk nodes.

use super::cursor::{Budget, Cursor, FileCtx};
use super::error::Result;

const WHAT: &str = "v1 B-tree node";

pub(crate) const GROUP_NODE: u8 = 0;
pub(crate) const CHUNK_NODE: u8 = 1;

/// The fixed part of a node, with the cursor left at the first key.
pub(crate) struct Node<'a> {
    pub level: u8,
    pub entries: usize,
    pub cursor: Cursor<'a>,
}

/// Reads a node header and checks its type and, when known, its level.
pub(crate) fn node<'a>(
    ctx: &FileCtx<'a>,
    addr: u64,
    node_type: u8,
    expected_level: Option<u8>,
    budget: &mut Budget,
) -> Result<Node<'a>> {
    budget.spend(WHAT, addr)?;
    let mut c = ctx.cursor(addr, WHAT)?;
    c.signature(b"TREE")?;
    let found_type = c.u8()?;
    if found_type != node_type {
        return Err(c.corrupt(format!("node type {found_type}, expected {node_type}")));
    }
    let level = c.u8()?;
    if let Some(expected) = expected_level
        && level != expected
    {
        // Requiring each child to sit exactly one level lower also rules
        // out cycles.
        return Err(c.corrupt(format!("level {level}, expected {expected}")));
    }
    let entries = usize::from(c.u16()?);
    c.raw_offset()?; // left sibling
    c.raw_offset()?; // right sibling
    Ok(Node {
        level,
        entries,
        cursor: c,
    })
}

/// Level expected for the children of a node at `level`.
pub(crate) fn child_level(level: u8) -> Option<u8> {
    level.checked_sub(1)
}
