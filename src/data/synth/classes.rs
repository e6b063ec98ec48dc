//! The classes the synthetic scenes contain, and the raw label ids each dataset stores for them.
//!
//! Only the ids the generator writes are listed: the KITTI-360 / Cityscapes label `id`s of
//! autonomousvision/kitti360Scripts `kitti360scripts/helpers/labels.py`. The id → trainId
//! tables (`codeps14`, `cityscapes19`) and the Cityscapes-DVPS void value are the readers'
//! (`crate::data::labels`), used here so that writer and readers cannot disagree.

use crate::data::labels::{self, LabelSet, IGNORE};

/// A semantic class of the synthetic scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Class {
    Road,
    Sidewalk,
    /// painted parking bays: a class both label sets ignore (KITTI-360 id 9 → trainId 255)
    Parking,
    Building,
    Pole,
    TrafficSign,
    Vegetation,
    Terrain,
    Sky,
    Person,
    Car,
}

impl Class {
    pub const ALL: [Class; 11] = [
        Class::Road,
        Class::Sidewalk,
        Class::Parking,
        Class::Building,
        Class::Pole,
        Class::TrafficSign,
        Class::Vegetation,
        Class::Terrain,
        Class::Sky,
        Class::Person,
        Class::Car,
    ];

    /// KITTI-360 / Cityscapes label `id` (the value of `semantic/*.png`).
    pub fn label_id(self) -> u8 {
        match self {
            Class::Road => 7,
            Class::Sidewalk => 8,
            Class::Parking => 9,
            Class::Building => 11,
            Class::Pole => 17,
            Class::TrafficSign => 20,
            Class::Vegetation => 21,
            Class::Terrain => 22,
            Class::Sky => 23,
            Class::Person => 24,
            Class::Car => 26,
        }
    }

    /// Cityscapes `trainId` (0–18), or `None` for a class the 19-class set ignores.
    pub fn train_id(self) -> Option<u8> {
        let t = LabelSet::Cityscapes19.raw_id_table()[self.label_id() as usize];
        (t != IGNORE).then_some(t)
    }

    /// A thing class (has instances in the Cityscapes convention: trainIds 11–18).
    pub fn is_thing(self) -> bool {
        matches!(self, Class::Person | Class::Car)
    }

    /// KITTI-360 also stores instance ids for some stuff classes (`hasInstances` in
    /// kitti360Scripts `labels.py`: building, pole, traffic sign); the generator writes them for
    /// buildings and poles, as the real `instance/*.png` do.
    pub fn kitti360_has_instances(self) -> bool {
        matches!(
            self,
            Class::Building | Class::Pole | Class::Person | Class::Car
        )
    }

    /// Cityscapes colour of the class (`semantic_rgb/*.png`), from `labels.py`.
    pub fn color(self) -> [u8; 3] {
        match self {
            Class::Road => [128, 64, 128],
            Class::Sidewalk => [244, 35, 232],
            Class::Parking => [250, 170, 160],
            Class::Building => [70, 70, 70],
            Class::Pole => [153, 153, 153],
            Class::TrafficSign => [220, 220, 0],
            Class::Vegetation => [107, 142, 35],
            Class::Terrain => [152, 251, 152],
            Class::Sky => [70, 130, 180],
            Class::Person => [220, 20, 60],
            Class::Car => [0, 0, 142],
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Class::Road => "road",
            Class::Sidewalk => "sidewalk",
            Class::Parking => "parking",
            Class::Building => "building",
            Class::Pole => "pole",
            Class::TrafficSign => "traffic sign",
            Class::Vegetation => "vegetation",
            Class::Terrain => "terrain",
            Class::Sky => "sky",
            Class::Person => "person",
            Class::Car => "car",
        }
    }
}

/// Cityscapes-DVPS void: class 32, written as 32·1000 (ViP-DeepLab `cityscapes-dvps/README.md`).
pub const DVPS_VOID: u16 = labels::VOID_PANOPTIC as u16;

/// Label divisor of every `class·1000 + instance` encoding written here.
pub const LABEL_DIVISOR: u16 = labels::LABEL_DIVISOR as u16;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_distinct_and_things_are_cityscapes_things() {
        let mut ids: Vec<u8> = Class::ALL.iter().map(|c| c.label_id()).collect();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), Class::ALL.len());
        assert_eq!(Class::Parking.train_id(), None);
        assert_eq!(Class::Car.train_id(), Some(13));
        for c in Class::ALL {
            if let Some(t) = c.train_id() {
                assert_eq!(c.is_thing(), (11..=18).contains(&t), "{}", c.name());
                assert_eq!(LabelSet::Cityscapes19.classes()[t as usize].name, c.name());
            }
        }
    }
}
