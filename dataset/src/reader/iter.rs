//! The iterators over a shard's objects and annotations, and [`Recovered`], what a damaged
//! shard gives back: everything whole, then the error.

use super::assemble::Assembler;
use super::cursor::Cursor;
use super::damage::Damage;
use super::ShardReader;
use crate::record::ObjectRecord;
use crate::{DatasetError, ObjectAnnotation, Result, Topic};
use prost::Message;
use std::collections::VecDeque;

/// Items read from a shard, and the error that stopped or marred the read, if any. A damaged
/// shard gives `items` = everything that was whole, and `error` = what was wrong.
#[derive(Debug)]
pub struct Recovered<T> {
    /// Everything whole that was read, in shard order.
    pub items: Vec<T>,
    /// What was wrong with the shard, if anything.
    pub error: Option<DatasetError>,
}

impl<T> Recovered<T> {
    /// The items, or the error if there was one (the items are then dropped).
    pub fn into_result(self) -> Result<Vec<T>> {
        match self.error {
            Some(e) => Err(e),
            None => Ok(self.items),
        }
    }

    pub(super) fn collect(iter: impl Iterator<Item = Result<T>>) -> Self {
        let mut items = Vec::new();
        let mut error = None;
        for r in iter {
            match r {
                Ok(t) => items.push(t),
                Err(e) => error = Some(e),
            }
        }
        Recovered { items, error }
    }
}

/// Iterator over the complete objects of a shard; see [`ShardReader::objects`].
pub struct Objects<'r> {
    cursor: Cursor<'r>,
    asm: Assembler,
    ready: VecDeque<ObjectRecord>,
    emitted: usize,
    done: bool,
    error: Option<DatasetError>,
    only: Option<String>,
}

impl std::fmt::Debug for Objects<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Objects")
            .field("emitted", &self.emitted)
            .field("done", &self.done)
            .field("only", &self.only)
            .field("error", &self.error)
            .finish_non_exhaustive()
    }
}

impl<'r> Objects<'r> {
    /// Objects of the chunks logged in `window` (all when `None`); with `only`, just that one.
    pub(super) fn new(
        reader: &'r ShardReader,
        window: Option<(u64, u64)>,
        only: Option<String>,
    ) -> Self {
        Objects {
            cursor: reader.cursor(&[Topic::Annotation, Topic::Surface, Topic::View], window),
            asm: Assembler::default(),
            ready: VecDeque::new(),
            emitted: 0,
            done: false,
            error: None,
            only,
        }
    }

    fn final_error(&mut self) -> Option<DatasetError> {
        let leftovers = std::mem::take(&mut self.asm.pending);
        let truncated = self.cursor.is_cut();
        if !truncated {
            // In a full-length shard a partial object is damage; in a cut one the object being
            // written is expected to be partial and is only counted.
            let end = self.cursor.walk().file_len();
            for (id, p) in &leftovers {
                self.cursor.walk_mut().damage.push(Damage::corrupt(
                    end,
                    format!("object {id} incomplete: missing {}", p.describe()),
                ));
            }
        }
        // Objects completed in the last step are still handed out before the error.
        let complete = self.emitted + self.ready.len();
        let incomplete = if truncated { leftovers.len() } else { 0 };
        self.cursor.finish_error(complete, incomplete)
    }
}

impl Iterator for Objects<'_> {
    type Item = Result<ObjectRecord>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(o) = self.ready.pop_front() {
                self.emitted += 1;
                return Some(Ok(o));
            }
            if self.done {
                return self.error.take().map(Err);
            }
            let asm = &mut self.asm;
            let ready = &mut self.ready;
            let only = self.only.as_deref();
            let more = self.cursor.step(&mut |topic, _, data, offset, damage| {
                if let Some(o) = asm.push(topic, data, offset, damage) {
                    if only.is_none_or(|id| id == o.annotation.object_id) {
                        ready.push_back(o);
                    }
                }
            });
            if !more {
                self.done = true;
                // A windowed lookup sees only some chunks, so what is missing there is not damage.
                if self.only.is_none() {
                    self.error = self.final_error();
                }
            }
        }
    }
}

/// Iterator over the annotations of a shard; see [`ShardReader::annotations`].
pub struct Annotations<'r> {
    cursor: Cursor<'r>,
    ready: VecDeque<ObjectAnnotation>,
    emitted: usize,
    done: bool,
    error: Option<DatasetError>,
}

// The cursor holds the shard's bytes; what a debug print needs is where the iteration stands.
impl std::fmt::Debug for Annotations<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Annotations")
            .field("emitted", &self.emitted)
            .field("done", &self.done)
            .field("error", &self.error)
            .finish_non_exhaustive()
    }
}

impl<'r> Annotations<'r> {
    /// Every annotation of `reader`, reading only the chunks that hold annotations.
    pub(super) fn new(reader: &'r ShardReader) -> Self {
        Annotations {
            cursor: reader.cursor(&[Topic::Annotation], None),
            ready: VecDeque::new(),
            emitted: 0,
            done: false,
            error: None,
        }
    }
}

impl Iterator for Annotations<'_> {
    type Item = Result<ObjectAnnotation>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(a) = self.ready.pop_front() {
                self.emitted += 1;
                return Some(Ok(a));
            }
            if self.done {
                return self.error.take().map(Err);
            }
            let ready = &mut self.ready;
            let more = self.cursor.step(&mut |topic, _, data, offset, damage| {
                if topic == Topic::Annotation {
                    match ObjectAnnotation::decode(data) {
                        Ok(a) => ready.push_back(a),
                        Err(e) => damage.push(Damage::undecodable(offset, topic, &e)),
                    }
                }
            });
            if !more {
                self.done = true;
                // Annotations of the last step are still handed out before the error.
                let complete = self.emitted + self.ready.len();
                self.error = self.cursor.finish_error(complete, 0);
            }
        }
    }
}
