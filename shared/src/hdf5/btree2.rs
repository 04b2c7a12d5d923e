//! Version 2 B-trees (`BTHD`, `BTIN`, `BTLF`), walked in full.

use super::checksum::verify;
use super::cursor::{Budget, FileCtx};
use super::error::{Result, corrupt};

const WHAT: &str = "v2 B-tree";
/// Signature, version, type and checksum of every node.
const NODE_OVERHEAD: u64 = 10;
/// Real trees are a few levels deep; deeper ones are corrupt.
const MAX_DEPTH: u16 = 32;

/// Record type of the link-name index of dense groups.
pub(crate) const LINK_NAME_RECORDS: u8 = 5;
/// Record types of the chunk index of datasets, unfiltered and filtered.
pub(crate) const CHUNK_RECORDS: u8 = 10;
pub(crate) const FILTERED_CHUNK_RECORDS: u8 = 11;

/// Bytes needed to store numbers up to `n`, as the library computes it.
fn enc_size(n: u64) -> u64 {
    u64::from(n.max(1).ilog2() / 8 + 1)
}

struct Tree {
    node_size: u64,
    record_size: u64,
    /// Per depth: bytes of the "records in child" and "total records in
    /// subtree" fields of the pointers to children of that depth.
    nrec_size: u64,
    cum_size: Vec<u64>,
}

/// The records of the tree whose header is at `addr`, each as the absolute
/// offset of its bytes; `record_size` is also returned. With `hash`, only
/// records whose first four bytes (the name hash of link records) equal it
/// are returned, and only subtrees that can hold them are read.
pub(crate) fn records(
    ctx: &FileCtx<'_>,
    addr: u64,
    tree_type: u8,
    hash: Option<u32>,
    budget: &mut Budget,
) -> Result<(Vec<u64>, u64)> {
    let mut c = ctx.cursor(addr, WHAT)?;
    c.signature(b"BTHD")?;
    let version = c.u8()?;
    if version != 0 {
        return Err(c.corrupt(format!("unknown version {version}")));
    }
    let found = c.u8()?;
    if found != tree_type {
        return Err(c.corrupt(format!("record type {found}, expected {tree_type}")));
    }
    let node_size = u64::from(c.u32()?);
    let record_size = u64::from(c.u16()?);
    let depth = c.u16()?;
    c.skip(2)?; // split and merge percentages
    let root = c.addr()?;
    let root_nrec = u64::from(c.u16()?);
    let _total = c.length()?;
    verify(ctx, WHAT, addr, c.pos() - addr)?;
    if record_size == 0 || node_size <= NODE_OVERHEAD + record_size {
        return Err(c.corrupt(format!(
            "node size {node_size} cannot hold records of {record_size} bytes"
        )));
    }
    if depth > MAX_DEPTH {
        return Err(c.corrupt(format!("depth {depth} exceeds {MAX_DEPTH}")));
    }
    let tree =
        layout(ctx, node_size, record_size, depth).ok_or_else(|| c.corrupt("node size is too small"))?;
    let mut out = Vec::new();
    if let Some(root) = root {
        let mut walker = Walker {
            ctx,
            tree: &tree,
            hash,
            budget,
            out: &mut out,
        };
        walker.walk(root, depth, root_nrec)?;
    }
    Ok((out, record_size))
}

/// Field sizes of internal-node pointers, following the library's
/// derivation from the node and record sizes.
fn layout(ctx: &FileCtx<'_>, node_size: u64, record_size: u64, depth: u16) -> Option<Tree> {
    let leaf_max = (node_size - NODE_OVERHEAD) / record_size;
    let nrec_size = enc_size(leaf_max);
    let addr = u64::from(ctx.offset_size);
    let mut cum_max = vec![leaf_max];
    let mut cum_size = vec![0];
    for d in 1..=u64::from(depth) {
        let prev = usize::try_from(d - 1).ok()?;
        let pointer = addr + nrec_size + if d > 1 { *cum_size.get(prev)? } else { 0 };
        let max = node_size.checked_sub(NODE_OVERHEAD + pointer)? / (record_size + pointer);
        let cum = max
            .checked_add(1)?
            .checked_mul(*cum_max.get(prev)?)?
            .checked_add(max)?;
        cum_max.push(cum);
        cum_size.push(enc_size(cum));
    }
    Some(Tree {
        node_size,
        record_size,
        nrec_size,
        cum_size,
    })
}

struct Walker<'w, 'a> {
    ctx: &'w FileCtx<'a>,
    tree: &'w Tree,
    hash: Option<u32>,
    budget: &'w mut Budget,
    out: &'w mut Vec<u64>,
}

impl Walker<'_, '_> {
    fn record_hash(&self, at: u64) -> Result<u32> {
        let bytes = self.ctx.bytes(at, 4)?;
        Ok(bytes.iter().rev().fold(0u32, |acc, &b| (acc << 8) | u32::from(b)))
    }

    fn walk(&mut self, addr: u64, depth: u16, nrec: u64) -> Result<()> {
        let (ctx, tree) = (self.ctx, self.tree);
        let what = if depth == 0 {
            "v2 B-tree leaf node"
        } else {
            "v2 B-tree internal node"
        };
        self.budget.spend(what, addr)?;
        let mut c = ctx.region(addr, tree.node_size, what)?;
        c.signature(if depth == 0 { b"BTLF" } else { b"BTIN" })?;
        c.skip(2)?; // version and type, already checked in the header
        let records_at = c.pos();
        let records_len = nrec
            .checked_mul(tree.record_size)
            .ok_or_else(|| c.corrupt("record count overflows"))?;
        c.take_u64(records_len)?;
        let record = |i: u64| records_at + i * tree.record_size;
        if depth == 0 {
            verify(ctx, what, addr, c.pos() - addr)?;
            for i in 0..nrec {
                self.budget.spend(what, addr)?;
                if self.hash.is_none() || self.hash == Some(self.record_hash(record(i))?) {
                    self.out.push(record(i));
                }
            }
            return Ok(());
        }
        let cum = tree
            .cum_size
            .get(usize::from(depth - 1))
            .copied()
            .ok_or_else(|| corrupt(what, addr, "depth out of range"))?;
        let mut children = Vec::new();
        for _ in 0..=nrec {
            self.budget.spend(what, addr)?;
            let child = c.required_addr("child node")?;
            let child_nrec = c.uint(usize::try_from(tree.nrec_size).unwrap_or(8))?;
            if depth > 1 {
                c.uint(usize::try_from(cum).unwrap_or(8))?;
            }
            children.push((child, child_nrec));
        }
        verify(ctx, what, addr, c.pos() - addr)?;
        for (i, (child, child_nrec)) in (0u64..).zip(children) {
            // Child i holds the keys between records i-1 and i, inclusive
            // at both ends because equal hashes may straddle a record.
            let wanted = match self.hash {
                None => true,
                Some(h) => {
                    (i == 0 || self.record_hash(record(i - 1))? <= h)
                        && (i == nrec || h <= self.record_hash(record(i))?)
                }
            };
            if wanted {
                self.walk(child, depth - 1, child_nrec)?;
            }
            if i < nrec && (self.hash.is_none() || self.hash == Some(self.record_hash(record(i))?)) {
                self.out.push(record(i));
            }
        }
        Ok(())
    }
}
