//! The assembler: an object's messages arrive on three topics (annotation, surface, views),
//! possibly in different chunks; this puts them back together by object id and hands out each
//! object once it is complete.

use super::damage::Damage;
use crate::record::ObjectRecord;
use crate::{ObjectAnnotation, PartialView, SurfaceCloud, Topic};
use prost::Message;

/// The parts of one object seen so far.
#[derive(Default)]
pub(crate) struct Partial {
    annotation: Option<ObjectAnnotation>,
    surface: Option<SurfaceCloud>,
    views: Vec<PartialView>,
}

impl Partial {
    fn is_complete(&self) -> bool {
        match &self.annotation {
            Some(a) => self.surface.is_some() && self.views.len() == a.num_views as usize,
            None => false,
        }
    }

    /// What the object still lacks, for an error message.
    pub(crate) fn describe(&self) -> String {
        let mut missing = Vec::new();
        if self.annotation.is_none() {
            missing.push("annotation".to_string());
        }
        if self.surface.is_none() {
            missing.push("surface".to_string());
        }
        if let Some(a) = &self.annotation {
            if self.views.len() != a.num_views as usize {
                missing.push(format!("{} of {} views", self.views.len(), a.num_views));
            }
        }
        missing.join(", ")
    }
}

/// Reassembles objects from their three topics by object id.
#[derive(Default)]
pub(crate) struct Assembler {
    /// Objects begun but not complete, in the order they were first seen.
    pub pending: Vec<(String, Partial)>,
}

impl Assembler {
    fn slot(&mut self, id: &str) -> &mut Partial {
        let i = match self.pending.iter().position(|(k, _)| k == id) {
            Some(i) => i,
            None => {
                self.pending.push((id.to_string(), Partial::default()));
                self.pending.len() - 1
            }
        };
        &mut self.pending[i].1
    }

    /// Adds one message; returns the object it completes, if any.
    pub(crate) fn push(
        &mut self,
        topic: Topic,
        data: &[u8],
        offset: u64,
        damage: &mut Vec<Damage>,
    ) -> Option<ObjectRecord> {
        let undecodable = |e: prost::DecodeError| Damage::undecodable(offset, topic, &e);
        let id = match topic {
            Topic::Annotation => match ObjectAnnotation::decode(data) {
                Ok(a) => {
                    let id = a.object_id.clone();
                    let slot = self.slot(&id);
                    if slot.annotation.is_some() {
                        damage.push(Damage::corrupt(
                            offset,
                            format!("object {id} appears twice"),
                        ));
                    }
                    slot.annotation = Some(a);
                    id
                }
                Err(e) => {
                    damage.push(undecodable(e));
                    return None;
                }
            },
            Topic::Surface => match SurfaceCloud::decode(data) {
                Ok(s) => {
                    let id = s.object_id.clone();
                    self.slot(&id).surface = Some(s);
                    id
                }
                Err(e) => {
                    damage.push(undecodable(e));
                    return None;
                }
            },
            Topic::View => match PartialView::decode(data) {
                Ok(v) => {
                    let id = v.object_id.clone();
                    self.slot(&id).views.push(v);
                    id
                }
                Err(e) => {
                    damage.push(undecodable(e));
                    return None;
                }
            },
            Topic::FoxgloveSurface | Topic::FoxglovePlanes => return None,
        };
        let i = self.pending.iter().position(|(k, _)| *k == id)?;
        if self.pending[i].1.is_complete() {
            let (_, p) = self.pending.remove(i);
            return Some(ObjectRecord {
                annotation: p.annotation?,
                surface: p.surface?,
                views: p.views,
                // Not stored per object: the shard's metadata holds the sum.
                audit: None,
            });
        }
        None
    }
}
