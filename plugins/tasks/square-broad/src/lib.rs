//! SQUARE-BROAD as a component: the whole plugin is the export of
//! [`mulligan_task_square::SquareBroad`] (geometry, ranges and sources are documented there).

mulligan_task_sdk::export_task!(mulligan_task_square::SquareBroad);
