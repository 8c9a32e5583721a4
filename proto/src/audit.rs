//! Sums of the wire's [`LabelAudit`]. The audit's rules (what counts as a disagreement and
//! why) are the labeler's (`uop_labeler::audit`), applied once per object where its labels are
//! made; everything after that (the shard writer, the coordinator, the manifest) only adds.

use crate::farm::v1::LabelAudit;

impl LabelAudit {
    /// Adds `o`'s counts to these.
    pub fn add(&mut self, o: &LabelAudit) {
        self.planes += o.planes;
        self.disagreements += o.disagreements;
        self.rocked_past_allowance += o.rocked_past_allowance;
        self.slid += o.slid;
        self.never_settled += o.never_settled;
        self.held_but_tips += o.held_but_tips;
        self.no_candidate += o.no_candidate;
    }

    /// The sum of some audits; `None` when there are none (as for shards written before the
    /// audit existed).
    pub fn sum<'a>(audits: impl IntoIterator<Item = &'a LabelAudit>) -> Option<LabelAudit> {
        audits.into_iter().fold(None, |acc, a| {
            let mut t = acc.unwrap_or_default();
            t.add(a);
            Some(t)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_add_every_count_and_none_is_no_audit() {
        let a = LabelAudit {
            planes: 3,
            disagreements: 2,
            rocked_past_allowance: 1,
            slid: 0,
            never_settled: 1,
            held_but_tips: 0,
            no_candidate: 4,
        };
        let b = LabelAudit {
            planes: 5,
            disagreements: 1,
            held_but_tips: 1,
            slid: 7,
            ..Default::default()
        };
        let s = LabelAudit::sum([&a, &b]).unwrap();
        assert_eq!(
            s,
            LabelAudit {
                planes: 8,
                disagreements: 3,
                rocked_past_allowance: 1,
                slid: 7,
                never_settled: 1,
                held_but_tips: 1,
                no_candidate: 4,
            }
        );
        assert_eq!(LabelAudit::sum([]), None);
    }
}
