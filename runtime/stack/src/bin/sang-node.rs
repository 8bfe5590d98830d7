//! One stage of the onboard cycle as its own process, building only that stage; started by the
//! launcher (`sang-robot --multiprocess`, `sang run --multiprocess`). `sang-node --help` lists the
//! options.

// Counts this thread's allocations, so that the run reports allocations per cycle per stage (a
// thread-local increment per allocation; no other cost).
#[global_allocator]
static ALLOC: sang_runtime::alloc_counter::CountingAllocator = sang_runtime::alloc_counter::CountingAllocator;

fn main() -> std::process::ExitCode {
    sang_stack::node_main(std::env::args().skip(1))
}
