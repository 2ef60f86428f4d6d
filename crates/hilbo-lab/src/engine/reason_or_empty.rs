//! An optional [`StopReason`] written as its name, and `None` as the empty
//! string (what journals that predate the field hold).

use hilbo_core::stopping::StopReason;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

pub(crate) fn serialize<S: Serializer>(v: &Option<StopReason>, s: S) -> Result<S::Ok, S::Error> {
    match v {
        Some(r) => r.serialize(s),
        None => s.serialize_str(""),
    }
}

pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<StopReason>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Written {
        Reason(StopReason),
        Other(serde::de::IgnoredAny),
    }
    Ok(match Written::deserialize(d)? {
        Written::Reason(r) => Some(r),
        Written::Other(_) => None,
    })
}
