//! `ar-reasoner`: the thin binary over [`ar_reasoner::run`].

fn main() -> anyhow::Result<()> {
    stack::service_main(stack::service::ServiceName::Reasoner, ar_reasoner::run)
}
