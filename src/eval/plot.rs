//! `eval --plot FILE.png`: PCP per body part and actor as grouped bars, so that which parts
//! fail, and for whom, shows at a glance. Mean-endpoint PCP (the table's first block); grid
//! lines at 50, 80, 90 and 100 %; the value above each bar. Text is drawn with a built-in
//! 5 x 7 pixel font (digits, capitals, a few signs), so no font file is needed.

use crate::error::{Error, Result};
use crate::eval::Evaluation;
use image::{Rgb, RgbImage};
use std::path::Path;

const COLOURS: [[u8; 3]; 6] = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75]];
const SCALE: u32 = 2;

/// Rows of a glyph, 5 bits each (bit 4 = leftmost column).
fn glyph(c: char) -> [u8; 7] {
    match c {
        '0' => [14, 17, 19, 21, 25, 17, 14],
        '1' => [4, 12, 4, 4, 4, 4, 14],
        '2' => [14, 17, 1, 2, 4, 8, 31],
        '3' => [30, 1, 1, 14, 1, 1, 30],
        '4' => [2, 6, 10, 18, 31, 2, 2],
        '5' => [31, 16, 30, 1, 1, 17, 14],
        '6' => [6, 8, 16, 30, 17, 17, 14],
        '7' => [31, 1, 2, 4, 8, 8, 8],
        '8' => [14, 17, 17, 14, 17, 17, 14],
        '9' => [14, 17, 17, 15, 1, 2, 12],
        '.' => [0, 0, 0, 0, 0, 12, 12],
        '%' => [24, 25, 2, 4, 8, 19, 3],
        '-' => [0, 0, 0, 14, 0, 0, 0],
        ',' => [0, 0, 0, 0, 12, 4, 8],
        '(' => [2, 4, 8, 8, 8, 4, 2],
        ')' => [8, 4, 2, 2, 2, 4, 8],
        'A' => [14, 17, 17, 31, 17, 17, 17],
        'B' => [30, 17, 17, 30, 17, 17, 30],
        'C' => [14, 17, 16, 16, 16, 17, 14],
        'D' => [30, 17, 17, 17, 17, 17, 30],
        'E' => [31, 16, 16, 30, 16, 16, 31],
        'F' => [31, 16, 16, 30, 16, 16, 16],
        'G' => [14, 17, 16, 23, 17, 17, 15],
        'H' => [17, 17, 17, 31, 17, 17, 17],
        'I' => [14, 4, 4, 4, 4, 4, 14],
        'K' => [17, 18, 20, 24, 20, 18, 17],
        'L' => [16, 16, 16, 16, 16, 16, 31],
        'M' => [17, 27, 21, 21, 17, 17, 17],
        'N' => [17, 25, 21, 19, 17, 17, 17],
        'O' => [14, 17, 17, 17, 17, 17, 14],
        'P' => [30, 17, 17, 30, 16, 16, 16],
        'R' => [30, 17, 17, 30, 20, 18, 17],
        'S' => [15, 16, 16, 14, 1, 1, 30],
        'T' => [31, 4, 4, 4, 4, 4, 4],
        'U' => [17, 17, 17, 17, 17, 17, 14],
        'V' => [17, 17, 17, 17, 17, 10, 4],
        'W' => [17, 17, 17, 21, 21, 21, 10],
        'X' => [17, 17, 10, 4, 10, 17, 17],
        'Y' => [17, 17, 10, 4, 4, 4, 4],
        _ => [0; 7],
    }
}

fn text(img: &mut RgbImage, x: u32, y: u32, s: &str, colour: Rgb<u8>) {
    for (i, c) in s.to_uppercase().chars().enumerate() {
        let g = glyph(c);
        for (row, bits) in g.iter().enumerate() {
            for col in 0..5 {
                if bits & (1 << (4 - col)) != 0 {
                    for dy in 0..SCALE {
                        for dx in 0..SCALE {
                            let (px, py) = (x + (i as u32 * 6 + col) * SCALE + dx, y + row as u32 * SCALE + dy);
                            if px < img.width() && py < img.height() {
                                img.put_pixel(px, py, colour);
                            }
                        }
                    }
                }
            }
        }
    }
}

fn rect(img: &mut RgbImage, x0: u32, y0: u32, x1: u32, y1: u32, colour: Rgb<u8>) {
    for y in y0..y1.min(img.height()) {
        for x in x0..x1.min(img.width()) {
            img.put_pixel(x, y, colour);
        }
    }
}

/// The picture: one group of bars per part (and "all"), one bar per actor.
pub fn render(e: &Evaluation, title: &str) -> RgbImage {
    let parts = ["HEAD", "TORSO", "UPPER ARM", "FOREARM", "THIGH", "SHIN", "ALL"];
    let actors = e.actors.len().max(1) as u32;
    let (bar, gap, left, top, plot_h) = (32u32, 24u32, 70u32, 60u32, 300u32);
    let group_w = actors * bar + gap;
    let width = left + parts.len() as u32 * group_w + 20;
    let height = top + plot_h + 70;
    let mut img = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    let black = Rgb([0, 0, 0]);
    let y_of = |pcp: f64| top + plot_h - ((pcp.clamp(0.0, 100.0) / 100.0) * plot_h as f64).round() as u32;
    for level in [0.0, 50.0, 80.0, 90.0, 100.0] {
        let y = y_of(level);
        rect(&mut img, left - 4, y, width - 20, y + 1, Rgb([200, 200, 200]));
        text(&mut img, 8, y.saturating_sub(7), &format!("{level:.0}%"), black);
    }
    text(&mut img, 8, 8, title, black);
    for (k, a) in e.actors.iter().enumerate() {
        let colour = Rgb(COLOURS[k % COLOURS.len()]);
        let x = 8 + k as u32 * 150;
        rect(&mut img, x, 32, x + 14, 46, colour);
        text(&mut img, x + 20, 33, &format!("ACTOR {}", a.id + 1), black);
        let s = &a.mean_endpoint;
        let values = [s.head, s.torso, s.upper_arm, s.forearm, s.thigh, s.shin, s.all];
        for (p, v) in values.iter().enumerate() {
            let x0 = left + p as u32 * group_w + k as u32 * bar;
            rect(&mut img, x0 + 2, y_of(*v), x0 + bar - 2, top + plot_h, colour);
            // Values under 100 are the interesting ones: print them above the bar, rounded
            // down so that 99.7 does not read as 100.
            if *v < 99.995 {
                text(&mut img, x0 + 4, y_of(*v).saturating_sub(16), &format!("{}", v.floor()), black);
            }
        }
    }
    for (p, name) in parts.iter().enumerate() {
        let x0 = left + p as u32 * group_w;
        for (i, word) in name.split(' ').enumerate() {
            text(&mut img, x0, top + plot_h + 8 + i as u32 * 18, word, black);
        }
    }
    img
}

pub fn write(path: &Path, e: &Evaluation, title: &str) -> Result<()> {
    let img = render(e, title);
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|err| Error::io(dir, err))?;
    }
    img.save_with_format(path, image::ImageFormat::Png).map_err(|err| Error::input(path.display(), format!("writing PNG: {err}")))
}
