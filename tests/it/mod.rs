mod cli;
mod common;
mod features;
mod fusion;
mod grid;
mod io;
mod sim;
mod traversability;
