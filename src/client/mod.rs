//! The planner-side subscriber API. Depends on the payload types only.
