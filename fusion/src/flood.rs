//! 4-connected flood fill over a row-major raster, shared by the grids of
//! the floor region and the regions of a ground-truth segmentation.

/// Visits the 4-connected component of `start` in a `width` x `height`
/// raster: `enter(i)` is called for `start` and for each 4-neighbour of a
/// visited cell, and returns whether that cell belongs to the component and
/// is visited now (it marks it, so that it is entered once). `start` must
/// be accepted by `enter` for anything to be visited.
pub fn flood_fill_4(
    width: usize,
    height: usize,
    start: usize,
    mut enter: impl FnMut(usize) -> bool,
) {
    if width == 0 || start >= width * height || !enter(start) {
        return;
    }
    let mut stack = vec![start];
    while let Some(i) = stack.pop() {
        let (x, y) = (i % width, i / width);
        let mut push = |j: usize| {
            if enter(j) {
                stack.push(j);
            }
        };
        if x > 0 {
            push(i - 1);
        }
        if x + 1 < width {
            push(i + 1);
        }
        if y > 0 {
            push(i - width);
        }
        if y + 1 < height {
            push(i + width);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fills_one_component_only() {
        // 4 x 3: a wall column at x = 2 splits the raster in two.
        #[rustfmt::skip]
        let open = [
            true, true, false, true,
            true, true, false, true,
            true, true, false, true,
        ];
        let mut seen = [false; 12];
        flood_fill_4(4, 3, 0, |i| {
            let take = open[i] && !seen[i];
            seen[i] = seen[i] || take;
            take
        });
        let filled: Vec<usize> = (0..12).filter(|i| seen[*i]).collect();
        assert_eq!(filled, vec![0, 1, 4, 5, 8, 9]);
    }
}
