//! Revolution assembly (docs/design.md §3.4): the decoders' event stream split into
//! revolutions on sync nodes, with each node's sample index (lost samples
//! counted) and the revolution's first sample index on the decoder's count.

use super::decode::{Event, Node};

/// Nodes kept per revolution at most (the SDK's cap).
pub const MAX_REVOLUTION_NODES: usize = 8192;

/// One node with its sample index inside the revolution (lost samples count,
/// so `index * us_per_sample` is the sample's time offset).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IndexedNode {
    /// The node.
    pub node: Node,
    /// Index from the revolution's first sample, gaps included.
    pub index: u32,
}

/// A complete revolution.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Revolution {
    /// Nodes in arrival order (not sorted: compensated angles straddle the
    /// boundary).
    pub nodes: Vec<IndexedNode>,
    /// Samples lost inside the revolution.
    pub lost_samples: u32,
    /// Sample index of the revolution's first sample (index 0), on the
    /// decoder's count ([`PacketMark::first_sample`]).
    pub first_sample: u64,
}

impl Revolution {
    /// Sample slots the revolution spans (received + lost).
    pub fn span(&self) -> u32 {
        self.nodes.last().map(|n| n.index + 1).unwrap_or(0)
    }
}

/// Splits the event stream into revolutions on sync nodes. Nodes before the
/// first sync are dropped (no partial first revolution), a restart throws the
/// partial revolution away, and at most [`MAX_REVOLUTION_NODES`] nodes are kept.
#[derive(Debug, Default)]
pub struct RevolutionAssembler {
    current: Revolution,
    next_index: u32,
    started: bool,
    discarded_nodes: u64,
    /// Samples seen (nodes and gaps), as the decoder counts them.
    total: u64,
}

impl RevolutionAssembler {
    /// A fresh assembler.
    pub fn new() -> Self {
        Self::default()
    }

    /// Nodes thrown away (before the first sync, after restarts, over the cap).
    pub fn discarded_nodes(&self) -> u64 {
        self.discarded_nodes
    }

    /// Forgets the partial revolution.
    pub fn reset(&mut self) {
        self.discarded_nodes += self.current.nodes.len() as u64;
        self.current = Revolution::default();
        self.next_index = 0;
        self.started = false;
    }

    /// Consumes one event; returns a revolution when one completes.
    pub fn push(&mut self, ev: &Event) -> Option<Revolution> {
        match *ev {
            Event::Node(n) => {
                let mut done = None;
                let here = self.total;
                self.total += 1;
                if n.sync {
                    if self.started && !self.current.nodes.is_empty() {
                        done = Some(std::mem::take(&mut self.current));
                    }
                    self.started = true;
                    self.next_index = 0;
                    self.current.first_sample = here;
                }
                if !self.started {
                    self.discarded_nodes += 1;
                    return done;
                }
                if self.current.nodes.len() >= MAX_REVOLUTION_NODES {
                    self.discarded_nodes += 1;
                } else {
                    self.current.nodes.push(IndexedNode {
                        node: n,
                        index: self.next_index,
                    });
                }
                self.next_index = self.next_index.saturating_add(1);
                done
            }
            Event::Gap { lost } => {
                self.total += lost as u64;
                if self.started {
                    self.current.lost_samples = self.current.lost_samples.saturating_add(lost);
                    self.next_index = self.next_index.saturating_add(lost);
                }
                None
            }
            Event::Restart => {
                self.reset();
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn assembler() {
        let n = |a: u16, sync: bool| {
            Event::Node(Node {
                angle_q6: a,
                dist_q2: 4,
                quality: 1,
                sync,
            })
        };
        let mut asm = RevolutionAssembler::new();
        let evs = [
            n(10, false),
            n(20, false),
            n(0, true),
            n(100, false),
            Event::Gap { lost: 3 },
            n(200, false),
            n(1, true),
            n(5, false),
            Event::Restart,
            n(6, false),
            n(2, true),
            n(3, false),
            n(4, true),
        ];
        let revs: Vec<Revolution> = evs.iter().filter_map(|e| asm.push(e)).collect();
        assert_eq!(revs.len(), 2);
        assert_eq!(revs[0].nodes.len(), 3);
        assert_eq!(revs[0].lost_samples, 3);
        assert_eq!(revs[0].nodes[2].index, 5);
        assert_eq!(revs[0].span(), 6);
        assert_eq!(revs[1].nodes.len(), 2);
        assert_eq!(asm.discarded_nodes(), 2 + 2 + 1);
    }
}
