//! MoveNet MultiPose Lightning's heads decoded into people the way the model's own graph decodes
//! them (the post-processing behind its `StatefulPartitionedCall:0`, read off the ONNX graph), and
//! its keypoint maps' peaks. Decoding here rather than in the graph lets the network stop at its
//! heads, which is what lets it run transposed (`network`); `tests/detect.rs` checks the people
//! against the graph's own.

use crate::model::heatmap;

/// The heads the decoding reads, as the ONNX graph names them, in `Heads::planes`' order.
pub const HEADS: [&str; 6] = [
    "Sigmoid",
    "Sigmoid_1",
    "kpt_regress_0/conv2d_8/BiasAdd;kpt_regress_0/conv2d_8/Conv2D;conv2d_8/bias1",
    "kpt_offset_0/conv2d_9/BiasAdd;kpt_regress_0/conv2d_8/Conv2D;kpt_offset_0/conv2d_9/Conv2D;conv2d_9/bias1",
    "box_scale_0/conv2d_5/BiasAdd;box_scale_0/conv2d_5/Conv2D;conv2d_5/bias1",
    "box_offset_0/conv2d_6/BiasAdd;box_scale_0/conv2d_5/Conv2D;box_offset_0/conv2d_6/Conv2D;conv2d_6/bias1",
];
/// Channels of each head: the person-centre map; a map per keypoint, every person's peaks in
/// it; per keypoint the (y, x) from a centre to it; per keypoint its (y, x) sub-cell offset; the
/// box's (height, width) before a ReLU; the box centre's (y, x) offset from the centre cell.
pub const CHANNELS: [usize; 6] = [1, 17, 34, 34, 2, 2];
/// The heads' cells, input pixels.
pub const STRIDE: usize = 4;

/// People the graph decodes per frame (its top-k of centres).
const PEOPLE: usize = 6;
/// A centre is a cell the 5 x 5 maximum around it equals to within this (the graph's numbers).
const CENTRE_WINDOW: usize = 5;
const CENTRE_TOLERANCE: f32 = 1.013_278_961_181_640_6e-6;
/// A keypoint is the cell of its map that is highest once weighted by exp(-d^2 / (SPREAD x the
/// map's short side)), d the distance in cells from where the centre's regression puts it,
/// inside the person's box.
const SPREAD: f32 = 0.300_048_828_125;
/// The person's score: the centre's times the mean of its keypoints' scores above this.
const KEYPOINT_FLOOR: f32 = 0.126_953_125;

/// One frame's heads, each a channel-major stack of `height x width` row-major planes.
pub struct Heads {
    pub width: usize,
    pub height: usize,
    /// In `HEADS`' order, `CHANNELS[i]` planes each.
    pub planes: [Vec<f32>; 6],
}

/// A person as decoded: 17 (x, y input pixels, score), and the person's score.
#[derive(Clone, Debug, PartialEq)]
pub struct Decoded {
    pub keypoints: [[f32; 3]; 17],
    pub score: f32,
}

impl Heads {
    fn at(&self, head: usize, channel: usize, x: usize, y: usize) -> f32 {
        self.planes[head][(channel * self.height + y) * self.width + x]
    }

    /// Keypoint k's heat map.
    pub fn map(&self, k: usize) -> &[f32] {
        let n = self.width * self.height;
        &self.planes[1][k * n..(k + 1) * n]
    }

    /// The graph's six people, in its order (centres strongest first), low scores included.
    pub fn people(&self) -> Vec<Decoded> {
        let (w, h) = (self.width, self.height);
        let centres = self.centres();
        let boxes: Vec<[f32; 4]> = centres.iter().map(|&(_, x, y)| self.cell_box(x, y)).collect();
        let denominator = (w.min(h) as f32) * SPREAD;
        // weighted(p, k, x, y): keypoint k's map at (x, y) weighted towards person p, 0 outside
        // p's box.
        let regressed: Vec<[(f32, f32); 17]> = centres.iter().map(|&(_, x, y)| std::array::from_fn(|k| (x as f32 + self.at(2, 2 * k + 1, x, y), y as f32 + self.at(2, 2 * k, x, y)))).collect();
        let weighted = |p: usize, k: usize, x: usize, y: usize| {
            let [y0, x0, y1, x1] = boxes[p];
            let (fx, fy) = (x as f32, y as f32);
            if !(fy >= y0 && fy < y1 && fx >= x0 && fx < x1) {
                return 0.0;
            }
            let (rx, ry) = regressed[p][k];
            let (dy, dx) = (fy - ry, fx - rx);
            self.at(1, k, x, y) * (-(dy * dy + dx * dx) / denominator).exp()
        };
        let mut out = Vec::with_capacity(centres.len());
        for (p, &(centre_score, _, _)) in centres.iter().enumerate() {
            let [y0, x0, y1, x1] = boxes[p];
            let keypoints: [[f32; 3]; 17] = std::array::from_fn(|k| {
                // The first cell of the highest value in raster order (the graph's argmax); an
                // empty box or an all-zero map leaves the first cell of the map.
                let (mut best, mut at) = (0.0f32, (0, 0));
                for y in (y0.ceil() as usize)..(y1.ceil() as usize).min(h) {
                    for x in (x0.ceil() as usize)..(x1.ceil() as usize).min(w) {
                        let v = weighted(p, k, x, y);
                        if v > best {
                            (best, at) = (v, (x, y));
                        }
                    }
                }
                let (x, y) = at;
                let score = (0..centres.len()).map(|q| weighted(q, k, x, y)).fold(0.0f32, f32::max);
                let s = STRIDE as f32;
                [(x as f32 + self.at(3, 2 * k + 1, x, y)) * s, (y as f32 + self.at(3, 2 * k, x, y)) * s, score]
            });
            let kept: Vec<f32> = keypoints.iter().map(|k| k[2]).filter(|&s| s > KEYPOINT_FLOOR).collect();
            let score = centre_score * kept.iter().sum::<f32>() / (kept.len().max(1) as f32);
            out.push(Decoded { keypoints, score });
        }
        out
    }

    /// The strongest `PEOPLE` centres (value, x, y): the cells the 5 x 5 maximum around them
    /// equals (the others count 0), ties in raster order.
    fn centres(&self) -> Vec<(f32, usize, usize)> {
        let (w, h) = (self.width, self.height);
        let r = CENTRE_WINDOW / 2;
        let mut all: Vec<(f32, usize)> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let v = self.at(0, 0, x, y);
                let mut max = f32::NEG_INFINITY;
                for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                    for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                        max = max.max(self.at(0, 0, xx, yy));
                    }
                }
                (if (v - max).abs() < CENTRE_TOLERANCE { v } else { 0.0 }, i)
            })
            .collect();
        all.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        all.into_iter().take(PEOPLE).map(|(v, i)| (v, i % w, i / w)).collect()
    }

    /// The box of the person centred on cell (x, y): [ymin, xmin, ymax, xmax] in cells, within
    /// the map.
    fn cell_box(&self, x: usize, y: usize) -> [f32; 4] {
        let (cy, cx) = (y as f32 + self.at(5, 0, x, y), x as f32 + self.at(5, 1, x, y));
        let (half_h, half_w) = (self.at(4, 0, x, y).max(0.0) * 0.5, self.at(4, 1, x, y).max(0.0) * 0.5);
        let (h, w) = (self.height as f32, self.width as f32);
        let clip = |v: f32, to: f32| v.min(to).max(0.0);
        [clip(cy - half_h, h), clip(cx - half_w, w), clip(cy + half_h, h), clip(cx + half_w, w)]
    }

    /// Every peak of each keypoint's heat map (`heatmap::peaks`: a cell of at least 0.1 that no
    /// neighbour exceeds) placed as MoveNet places its people's keypoints, cell + the offset
    /// head's sub-cell offset, times the stride (checked: 1715 of the demo's 2104 keypoints
    /// scored 0.5 or more are a peak so placed to 0.05 input pixels; the others MoveNet took
    /// from a cell nearer the person's centre): (x, y input pixels, the map's value).
    pub fn peaks(&self) -> Vec<Vec<[f32; 3]>> {
        let s = STRIDE as f32;
        (0..17)
            .map(|k| {
                heatmap::peaks(self.map(k), self.width as u32, self.height as u32)
                    .into_iter()
                    .map(|(v, x, y)| {
                        let (x, y) = (x as usize, y as usize);
                        [(x as f32 + self.at(3, 2 * k + 1, x, y)) * s, (y as f32 + self.at(3, 2 * k, x, y)) * s, v]
                    })
                    .collect()
            })
            .collect()
    }
}
