//! Choosing the ensemble's output: the first certified estimate in the user's preference
//! order, else the preferred (first) estimator's corrected estimate.

/// Index of the selected estimate given each estimate's certificate, in preference order;
/// `None` only when there are no estimates.
pub fn select_output(certified: &[bool]) -> Option<usize> {
    if certified.is_empty() {
        return None;
    }
    Some(certified.iter().position(|c| *c).unwrap_or(0))
}

#[cfg(test)]
mod tests {
    #[test]
    fn first_certified_else_first() {
        assert_eq!(super::select_output(&[false, true, true]), Some(1));
        assert_eq!(super::select_output(&[false, false]), Some(0));
        assert_eq!(super::select_output(&[]), None);
    }
}
