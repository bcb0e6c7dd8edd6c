//! Nested-pad bundle pose (fiducials.md §1.4 "ours", §11): placeholder until part 2 lands.
