//! Group membership: old-style symbol tables, compact link messages and
//! dense link storage.

use super::btree1::{self, GROUP_NODE, child_level};
use super::btree2::{self, LINK_NAME_RECORDS};
use super::checksum::lookup3;
use super::cursor::{Budget, Cursor, FileCtx};
use super::error::{Result, limit};
use super::fractal_heap::FractalHeap;
use super::local_heap::LocalHeap;
use super::messages::{self, Link, LinkInfo, LinkTarget, SymbolTable};
use super::object_header::{MSG_GROUP_INFO, MSG_LINK, MSG_LINK_INFO, MSG_SYMBOL_TABLE, ObjectHeader};

/// B-trees deeper than this are corrupt (a full tree of this height would
/// need more entries than any file can hold).
const MAX_LEVEL: u8 = 32;

/// How a group stores its members.
#[derive(Clone, Debug)]
pub(crate) enum Group {
    SymbolTable(SymbolTable),
    Links {
        compact: Vec<Link>,
        dense: Option<LinkInfo>,
    },
}

/// The group stored in `header`, or `None` when the object is not a group.
pub(crate) fn open(ctx: &FileCtx<'_>, header: &ObjectHeader) -> Result<Option<Group>> {
    if let Some(msg) = header.find(MSG_SYMBOL_TABLE) {
        let table = messages::symbol_table(&mut msg.body(ctx, "symbol table message")?)?;
        return Ok(Some(Group::SymbolTable(table)));
    }
    if !(header.has(MSG_LINK_INFO) || header.has(MSG_LINK) || header.has(MSG_GROUP_INFO)) {
        return Ok(None);
    }
    let compact = header
        .all(MSG_LINK)
        .map(|m| messages::link(&mut m.body(ctx, "link message")?))
        .collect::<Result<Vec<_>>>()?;
    let dense = match header.find(MSG_LINK_INFO) {
        Some(msg) => {
            Some(messages::link_info(&mut msg.body(ctx, "link info message")?)?).filter(|i| i.heap.is_some())
        }
        None => None,
    };
    Ok(Some(Group::Links { compact, dense }))
}

/// Every member of the group whose object header is at `at`, in storage
/// order.
pub(crate) fn links(ctx: &FileCtx<'_>, group: &Group, at: u64) -> Result<Vec<Link>> {
    let mut budget = Budget::for_file(ctx);
    let mut out = Vec::new();
    // Each name is stored once, so all of them fit in the file; a corrupt
    // index that repeats entries must not multiply a long name.
    let mut name_bytes = 0u64;
    let mut too_long = false;
    let mut collect = |link: Link| {
        name_bytes = name_bytes.saturating_add(link.name.len() as u64);
        too_long = name_bytes > ctx.len();
        out.push(link);
        too_long
    };
    match group {
        Group::SymbolTable(table) => {
            let heap = LocalHeap::read(ctx, table.heap)?;
            walk_symbols(ctx, &heap, table.btree, None, &mut budget, &mut collect)?;
        }
        Group::Links { compact, dense } => {
            compact.iter().cloned().for_each(|l| {
                collect(l);
            });
            if let Some(info) = dense {
                dense_links(ctx, info, &mut budget, None, &mut collect)?;
            }
        }
    }
    if too_long {
        return Err(limit(
            "group",
            at,
            "member names add up to more bytes than the file has",
        ));
    }
    Ok(out)
}

/// Where the member `name` points, if the group has it.
pub(crate) fn lookup(ctx: &FileCtx<'_>, group: &Group, name: &str) -> Result<Option<LinkTarget>> {
    let mut budget = Budget::for_file(ctx);
    match group {
        Group::SymbolTable(table) => {
            let heap = LocalHeap::read(ctx, table.heap)?;
            find_symbol(ctx, &heap, table.btree, None, &mut budget, name.as_bytes())
        }
        Group::Links { compact, dense } => {
            if let Some(link) = compact.iter().find(|l| l.name == name) {
                return Ok(Some(link.target.clone()));
            }
            let Some(info) = dense else { return Ok(None) };
            let mut found = None;
            dense_links(
                ctx,
                info,
                &mut budget,
                Some(lookup3(name.as_bytes())),
                &mut |link| {
                    if link.name == name {
                        found = Some(link.target);
                        true
                    } else {
                        false
                    }
                },
            )?;
            Ok(found)
        }
    }
}

/// Visits the links of dense storage (only those whose name hashes to
/// `hash`, when given) until `visit` returns true.
fn dense_links(
    ctx: &FileCtx<'_>,
    info: &LinkInfo,
    budget: &mut Budget,
    hash: Option<u32>,
    visit: &mut dyn FnMut(Link) -> bool,
) -> Result<()> {
    let (Some(heap_addr), Some(index)) = (info.heap, info.name_index) else {
        return Ok(());
    };
    let heap = FractalHeap::read(ctx, heap_addr)?;
    let (records, record_size) = btree2::records(ctx, index, LINK_NAME_RECORDS, hash, budget)?;
    for at in records {
        let mut rec = ctx.region(at, record_size, "link name index record")?;
        rec.skip(4)?; // name hash
        let (offset, len) = heap.object(ctx, rec.pos())?;
        let link = messages::link(&mut ctx.region(offset, len, "link message")?)?;
        if visit(link) {
            break;
        }
    }
    Ok(())
}

fn check_level(c: &Cursor<'_>, level: u8) -> Result<()> {
    if level > MAX_LEVEL {
        Err(c.corrupt(format!("B-tree level {level} exceeds {MAX_LEVEL}")))
    } else {
        Ok(())
    }
}

/// Visits every symbol of an old-style group B-tree until `visit` returns
/// true; returns whether it did.
fn walk_symbols(
    ctx: &FileCtx<'_>,
    heap: &LocalHeap<'_>,
    addr: u64,
    level: Option<u8>,
    budget: &mut Budget,
    visit: &mut dyn FnMut(Link) -> bool,
) -> Result<bool> {
    let node = btree1::node(ctx, addr, GROUP_NODE, level, budget)?;
    let mut c = node.cursor;
    check_level(&c, node.level)?;
    c.length()?; // first key
    for _ in 0..node.entries {
        budget.spend("v1 B-tree node", addr)?;
        let child = c.required_addr("B-tree child")?;
        c.length()?;
        let stop = match child_level(node.level) {
            None => symbol_node(ctx, heap, child, budget, visit)?,
            Some(l) => walk_symbols(ctx, heap, child, Some(l), budget, visit)?,
        };
        if stop {
            return Ok(true);
        }
    }
    Ok(false)
}

/// Finds `name` in an old-style group B-tree, descending only into the
/// child whose key range holds it.
fn find_symbol(
    ctx: &FileCtx<'_>,
    heap: &LocalHeap<'_>,
    addr: u64,
    level: Option<u8>,
    budget: &mut Budget,
    name: &[u8],
) -> Result<Option<LinkTarget>> {
    let node = btree1::node(ctx, addr, GROUP_NODE, level, budget)?;
    let mut c = node.cursor;
    check_level(&c, node.level)?;
    c.length()?;
    for _ in 0..node.entries {
        let child = c.required_addr("B-tree child")?;
        // The key after a child is the largest name in that child.
        let key = heap.string(c.length()?)?;
        if name > key {
            continue;
        }
        return match child_level(node.level) {
            Some(l) => find_symbol(ctx, heap, child, Some(l), budget, name),
            None => {
                let mut found = None;
                symbol_node(ctx, heap, child, budget, &mut |link| {
                    if link.name.as_bytes() == name {
                        found = Some(link.target);
                        true
                    } else {
                        false
                    }
                })?;
                Ok(found)
            }
        };
    }
    Ok(None)
}

/// Visits the entries of one symbol table node (`SNOD`).
fn symbol_node(
    ctx: &FileCtx<'_>,
    heap: &LocalHeap<'_>,
    addr: u64,
    budget: &mut Budget,
    visit: &mut dyn FnMut(Link) -> bool,
) -> Result<bool> {
    budget.spend("symbol table node", addr)?;
    let mut c = ctx.cursor(addr, "symbol table node")?;
    c.signature(b"SNOD")?;
    let version = c.u8()?;
    if version != 1 {
        return Err(c.corrupt(format!("unknown version {version}")));
    }
    c.skip(1)?;
    let count = c.u16()?;
    for _ in 0..count {
        budget.spend("symbol table node", addr)?;
        let name = heap.string(c.length()?)?;
        let object = c.addr()?;
        let cache_type = c.u32()?;
        c.skip(4)?;
        let scratch = c.array::<16>()?;
        let name = messages::utf8(&c, name, "member name")?;
        let target = if cache_type == 2 {
            // Soft link: the scratch pad holds the heap offset of its value.
            let [a, b, cc, d, ..] = scratch;
            let value = heap.string(u64::from(u32::from_le_bytes([a, b, cc, d])))?;
            LinkTarget::Soft(messages::utf8(&c, value, "soft link value")?)
        } else {
            LinkTarget::Hard(
                object.ok_or_else(|| c.corrupt(format!("member {name:?} has no object header")))?,
            )
        };
        if visit(Link { name, target }) {
            return Ok(true);
        }
    }
    Ok(false)
}
