//! The failure codes of the batched 2-D kernel's lanes, the first-failure rule that
//! sets them branch-free, and their [`FailureKind`]s.

use crate::FailureKind;

/// Failure codes of the batched kernel's lanes (0: the update succeeded).
pub(super) const CODE_NON_FINITE: u64 = 1;
pub(super) const CODE_DOMAIN: u64 = 2;
pub(super) const CODE_NOT_PD: u64 = 3;

pub(super) fn failure_kind(code: u64) -> FailureKind {
    match code {
        CODE_DOMAIN => FailureKind::Domain,
        CODE_NOT_PD => FailureKind::NotPositiveDefinite,
        _ => FailureKind::NonFinite,
    }
}

/// `code` unless it is 0 (an earlier check failed first), else `fail` if `bad`.
#[inline(always)]
pub(super) fn first_failure(code: u64, bad: bool, fail: u64) -> u64 {
    if code != 0 {
        code
    } else if bad {
        fail
    } else {
        0
    }
}
