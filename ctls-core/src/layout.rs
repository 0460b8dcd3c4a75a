//! How the unknowns split into local blocks and shared parameters.

use std::ops::Range;

/// How the unknowns split into local blocks and shared parameters.
///
/// The parameter vector is ordered `[block 0, block 1, …, shared]`. Every
/// equation may touch the parameters of at most one local block plus any
/// shared parameters: this is what makes the normal equations
/// block-arrowhead. A layout with no blocks (everything shared) is the
/// dense case.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParameterLayout {
    offsets: Vec<usize>,
    shared: usize,
}

impl ParameterLayout {
    /// All `n` parameters shared: no block structure.
    pub fn dense(n: usize) -> Self {
        Self {
            offsets: vec![0],
            shared: n,
        }
    }

    /// `blocks` local blocks of `block_size` parameters each, then `shared`
    /// shared parameters.
    pub fn uniform(blocks: usize, block_size: usize, shared: usize) -> Self {
        Self {
            offsets: (0..=blocks).map(|b| b * block_size).collect(),
            shared,
        }
    }

    /// Local blocks of the given sizes, then `shared` shared parameters.
    pub fn from_block_sizes(sizes: &[usize], shared: usize) -> Self {
        let mut offsets = Vec::with_capacity(sizes.len() + 1);
        offsets.push(0);
        let mut acc = 0;
        for s in sizes {
            acc += s;
            offsets.push(acc);
        }
        Self { offsets, shared }
    }

    /// Total number of parameters `L`.
    pub fn len(&self) -> usize {
        self.shared_start() + self.shared
    }

    /// Whether there are no parameters at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of local blocks.
    pub fn blocks(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Parameter indices of local block `b`.
    pub fn block(&self, b: usize) -> Range<usize> {
        self.offsets[b]..self.offsets[b + 1]
    }

    /// Number of shared parameters.
    pub fn shared(&self) -> usize {
        self.shared
    }

    /// Index of the first shared parameter.
    pub fn shared_start(&self) -> usize {
        self.offsets[self.offsets.len() - 1]
    }

    /// The local block that owns parameter `i`, or `None` if it is shared
    /// (or out of range).
    pub fn block_of(&self, i: usize) -> Option<usize> {
        if i >= self.shared_start() {
            return None;
        }
        // offsets is sorted; the owner is the last offset <= i.
        match self.offsets.binary_search(&i) {
            Ok(mut b) => {
                // Skip empty blocks that start at the same offset.
                while self.offsets[b + 1] == i {
                    b += 1;
                }
                Some(b)
            }
            Err(b) => Some(b - 1),
        }
    }

    /// Largest local block size.
    pub fn max_block_size(&self) -> usize {
        self.offsets.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_of_maps_parameters_to_owners() {
        let l = ParameterLayout::from_block_sizes(&[2, 0, 3], 2);
        assert_eq!(l.len(), 7);
        assert_eq!(l.block_of(0), Some(0));
        assert_eq!(l.block_of(1), Some(0));
        assert_eq!(l.block_of(2), Some(2));
        assert_eq!(l.block_of(4), Some(2));
        assert_eq!(l.block_of(5), None);
        assert_eq!(ParameterLayout::dense(3).block_of(0), None);
    }
}
