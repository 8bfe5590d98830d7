//! The robot: the onboard cycle on the built-in simulated scenario, in-process or as the launcher
//! of one `sang-node` process per stage (`--multiprocess`). `sang-robot --help` lists the options.

// Counts this thread's allocations, so that the run reports allocations per cycle per stage (a
// thread-local increment per allocation; no other cost).
#[global_allocator]
static ALLOC: sang_runtime::alloc_counter::CountingAllocator = sang_runtime::alloc_counter::CountingAllocator;

fn main() -> std::process::ExitCode {
    sang_stack::robot_main(std::env::args().skip(1))
}
