//! Label sets `codeps14` and `cityscapes19` and the raw-id → trainId tables of the readers.
//!
//! Sources: CoDEPS `datasets/codeps_labels.py`, `datasets/cityscapes.py`, `datasets/kitti_360.py`
//! (@555c306, after the "Fix label mapping" commit 3bee37a), kitti360Scripts `helpers/labels.py`,
//! cityscapesScripts `helpers/labels.py`. Raw ids are the Cityscapes-style label ids used by
//! Cityscapes `*_labelIds.png` and KITTI-360 `semantic/*.png`; KITTI-360 adds garage 34, gate 35,
//! smallpole 37.
use serde::{Deserialize, Serialize};

/// Ignore / void semantic label.
pub const IGNORE: u8 = 255;
/// Panoptic void id (class 32, as Cityscapes-DVPS writes it; docs/formats.md).
pub const VOID_PANOPTIC: i32 = 32_000;
/// Panoptic label divisor: id = class * 1000 + instance.
pub const LABEL_DIVISOR: i32 = 1000;

/// The semantic label set of the targets.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum LabelSet {
    /// CoDEPS's 14 classes, stuff 0-8, things 9-13
    #[default]
    Codeps14,
    /// Cityscapes trainIds 0-18, stuff 0-10, things 11-18
    Cityscapes19,
}

/// One class of a label set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClassInfo {
    pub name: &'static str,
    pub thing: bool,
    pub color: [u8; 3],
}

const fn c(name: &'static str, thing: bool, color: [u8; 3]) -> ClassInfo {
    ClassInfo { name, thing, color }
}

/// codeps14 (CoDEPS `datasets/codeps_labels.py`, `datasets/dataset.py`). Colours are
/// cityscapesScripts' except truck (and train in cityscapes19), moved away from car's (and bus's)
/// dark blue so that every thing class reads apart in the pictures (docs/formats.md, "Pictures").
const CODEPS14: [ClassInfo; 14] = [
    c("road", false, [128, 64, 128]),
    c("sidewalk", false, [244, 35, 232]),
    c("building", false, [70, 70, 70]),
    c("fence", false, [190, 153, 153]),
    c("pole", false, [153, 153, 153]),
    c("traffic sign", false, [220, 220, 0]),
    c("vegetation", false, [107, 142, 35]),
    c("terrain", false, [152, 251, 152]),
    c("sky", false, [70, 130, 180]),
    c("person", true, [220, 20, 60]),
    c("rider", true, [255, 0, 0]),
    c("car", true, [0, 0, 142]),
    c("truck", true, [0, 200, 120]),
    c("two-wheeler", true, [119, 11, 32]),
];

/// cityscapes19 (kitti360Scripts `labels.py` trainIds; colours from cityscapesScripts labels.py,
/// truck and train changed as in codeps14).
const CITYSCAPES19: [ClassInfo; 19] = [
    c("road", false, [128, 64, 128]),
    c("sidewalk", false, [244, 35, 232]),
    c("building", false, [70, 70, 70]),
    c("wall", false, [102, 102, 156]),
    c("fence", false, [190, 153, 153]),
    c("pole", false, [153, 153, 153]),
    c("traffic light", false, [250, 170, 30]),
    c("traffic sign", false, [220, 220, 0]),
    c("vegetation", false, [107, 142, 35]),
    c("terrain", false, [152, 251, 152]),
    c("sky", false, [70, 130, 180]),
    c("person", true, [220, 20, 60]),
    c("rider", true, [255, 0, 0]),
    c("car", true, [0, 0, 142]),
    c("truck", true, [0, 200, 120]),
    c("bus", true, [0, 60, 100]),
    c("train", true, [150, 100, 255]),
    c("motorcycle", true, [0, 0, 230]),
    c("bicycle", true, [119, 11, 32]),
];

/// Raw label id → cityscapes19 trainId, with KITTI-360's garage→building, gate→fence,
/// smallpole→pole (kitti360Scripts labels.py; CoDEPS kitti_360.py "cityscapes" mode).
const RAW_TO_CS19: [(u8, u8); 22] = [
    (7, 0),
    (8, 1),
    (11, 2),
    (34, 2),
    (12, 3),
    (13, 4),
    (35, 4),
    (17, 5),
    (37, 5),
    (19, 6),
    (20, 7),
    (21, 8),
    (22, 9),
    (23, 10),
    (24, 11),
    (25, 12),
    (26, 13),
    (27, 14),
    (28, 15),
    (31, 16),
    (32, 17),
    (33, 18),
];

/// Raw label id → codeps14 trainId (CoDEPS cityscapes.py + kitti_360.py after 3bee37a): wall
/// merges into building, motorcycle and bicycle into two-wheeler; traffic light, bus, train,
/// caravan, trailer, parking, guard rail → ignore.
const RAW_TO_CODEPS14: [(u8, u8); 19] = [
    (7, 0),
    (8, 1),
    (11, 2),
    (12, 2),
    (34, 2),
    (13, 3),
    (35, 3),
    (17, 4),
    (37, 4),
    (20, 5),
    (21, 6),
    (22, 7),
    (23, 8),
    (24, 9),
    (25, 10),
    (26, 11),
    (27, 12),
    (32, 13),
    (33, 13),
];

/// cityscapes19 trainId → codeps14 trainId (the composition of the two raw tables; used for
/// Cityscapes-DVPS, whose panoptic PNGs carry cityscapes19 trainIds).
const CS19_TO_CODEPS14: [u8; 19] = [
    0, 1, 2, 2, 3, 4, IGNORE, 5, 6, 7, 8, 9, 10, 11, 12, IGNORE, IGNORE, 13, 13,
];

impl LabelSet {
    pub fn name(self) -> &'static str {
        match self {
            LabelSet::Codeps14 => "codeps14",
            LabelSet::Cityscapes19 => "cityscapes19",
        }
    }

    pub fn classes(self) -> &'static [ClassInfo] {
        match self {
            LabelSet::Codeps14 => &CODEPS14,
            LabelSet::Cityscapes19 => &CITYSCAPES19,
        }
    }

    pub fn num_classes(self) -> usize {
        self.classes().len()
    }

    /// Whether trainId `t` is a thing class of this set (false for ignore).
    pub fn is_thing(self, t: u8) -> bool {
        self.classes().get(t as usize).is_some_and(|c| c.thing)
    }

    /// trainIds of the thing classes.
    pub fn thing_ids(self) -> Vec<u8> {
        (0..self.num_classes() as u8)
            .filter(|&t| self.is_thing(t))
            .collect()
    }

    /// Lookup table raw label id (0..=255) → trainId of this set (255 = ignore).
    pub fn raw_id_table(self) -> [u8; 256] {
        let pairs: &[(u8, u8)] = match self {
            LabelSet::Codeps14 => &RAW_TO_CODEPS14,
            LabelSet::Cityscapes19 => &RAW_TO_CS19,
        };
        let mut lut = [IGNORE; 256];
        for &(raw, t) in pairs {
            lut[raw as usize] = t;
        }
        lut
    }

    /// Map a cityscapes19 trainId (as in Cityscapes-DVPS) to this set; 255 for ignore.
    pub fn from_cityscapes19(self, t: u32) -> u8 {
        if t >= 19 {
            return IGNORE;
        }
        match self {
            LabelSet::Cityscapes19 => t as u8,
            LabelSet::Codeps14 => CS19_TO_CODEPS14[t as usize],
        }
    }
}

/// Whether `raw` is an id of the raw label tables: Cityscapes' 0..=33, KITTI-360's 34..=44, and
/// 255 (how -1, the license plate, is stored in 8 bits). Ids the label set merges into ignore
/// are known; anything else is a corrupt or foreign label map.
pub fn is_known_raw_id(raw: u8) -> bool {
    raw <= 44 || raw == 255
}

/// The raw ids outside the label tables ([`is_known_raw_id`]) in a label map, each with its
/// pixel count, ascending id.
pub fn unknown_raw_ids(data: &[u8]) -> Vec<(u8, usize)> {
    let mut hist = [0usize; 256];
    for &v in data {
        hist[v as usize] += 1;
    }
    (0..=255u8)
        .filter(|&id| hist[id as usize] > 0 && !is_known_raw_id(id))
        .map(|id| (id, hist[id as usize]))
        .collect()
}

/// `raw id 200 on 35 pixels, raw id 201 on 2 pixels` (the first five).
pub fn describe_unknown(ids: &[(u8, usize)]) -> String {
    let mut parts: Vec<String> = ids
        .iter()
        .take(5)
        .map(|(id, n)| format!("raw id {id} on {n} pixels"))
        .collect();
    if ids.len() > 5 {
        parts.push(format!("{} more ids", ids.len() - 5));
    }
    parts.join(", ")
}

/// A reader's warning, once per file and process, when a semantic PNG holds raw ids outside
/// the label tables (they are read as ignore); `pdcast check-data` reports them as problems.
pub fn warn_unknown_raw_ids(path: &std::path::Path, data: &[u8]) {
    use std::sync::{Mutex, OnceLock};
    static WARNED: OnceLock<Mutex<std::collections::BTreeSet<std::path::PathBuf>>> =
        OnceLock::new();
    let ids = unknown_raw_ids(data);
    if ids.is_empty() {
        return;
    }
    let mut seen = WARNED
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    if seen.insert(path.to_path_buf()) {
        eprintln!(
            "warning: {}: {} not in the label table, read as ignore (run pdcast check-data)",
            path.display(),
            describe_unknown(&ids)
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Thing instances are tinted by ±48 per channel in the pictures (`viz::panoptic_colormap`),
    /// so two thing classes (or a thing and void, black) much closer than 2·48 would blend; 70 keeps
    /// the cityscapesScripts pairs person / rider (72) and car / bus (73).
    #[test]
    fn thing_colours_read_apart() {
        for labels in [LabelSet::Codeps14, LabelSet::Cityscapes19] {
            let things: Vec<(&str, [u8; 3])> = labels
                .classes()
                .iter()
                .filter(|c| c.thing)
                .map(|c| (c.name, c.color))
                .chain([("void", [0, 0, 0])])
                .collect();
            for (i, a) in things.iter().enumerate() {
                for b in &things[i + 1..] {
                    let d =
                        a.1.iter()
                            .zip(b.1)
                            .map(|(&x, y)| (x as f64 - y as f64).powi(2));
                    let d = d.sum::<f64>().sqrt();
                    assert!(
                        d >= 70.0,
                        "{}: {} and {} are {d:.0} apart",
                        labels.name(),
                        a.0,
                        b.0
                    );
                }
            }
        }
    }

    #[test]
    fn tables_match_the_reference() {
        let cs = LabelSet::Cityscapes19;
        assert_eq!(cs.num_classes(), 19);
        assert_eq!(cs.thing_ids(), (11..19).collect::<Vec<u8>>());
        let cd = LabelSet::Codeps14;
        assert_eq!(cd.num_classes(), 14);
        assert_eq!(cd.thing_ids(), (9..14).collect::<Vec<u8>>());
        let lut = cd.raw_id_table();
        // gate 35 → fence 3 and smallpole 37 → pole 4 after CoDEPS 3bee37a
        assert_eq!((lut[35], lut[37], lut[34], lut[12]), (3, 4, 2, 2));
        assert_eq!(
            (lut[19], lut[28], lut[31], lut[6]),
            (IGNORE, IGNORE, IGNORE, IGNORE)
        );
        let lut = cs.raw_id_table();
        assert_eq!(
            (lut[35], lut[37], lut[34], lut[24], lut[33]),
            (4, 5, 2, 11, 18)
        );
        assert_eq!(lut[0], IGNORE);
    }

    #[test]
    fn unknown_raw_ids_are_counted() {
        let data = [7u8, 200, 200, 44, 255, 45, 0];
        assert_eq!(unknown_raw_ids(&data), vec![(45, 1), (200, 2)]);
        assert_eq!(
            describe_unknown(&unknown_raw_ids(&data)),
            "raw id 45 on 1 pixels, raw id 200 on 2 pixels"
        );
        assert!(unknown_raw_ids(&[0, 7, 33, 37]).is_empty());
    }

    #[test]
    fn cs19_to_codeps14_is_the_composition_of_the_raw_tables() {
        let (raw_cs, raw_cd) = (
            LabelSet::Cityscapes19.raw_id_table(),
            LabelSet::Codeps14.raw_id_table(),
        );
        for raw in 0..256usize {
            if raw_cs[raw] != IGNORE {
                assert_eq!(
                    LabelSet::Codeps14.from_cityscapes19(raw_cs[raw] as u32),
                    raw_cd[raw],
                    "raw id {raw}"
                );
            }
        }
        assert_eq!(LabelSet::Codeps14.from_cityscapes19(32), IGNORE);
    }
}
