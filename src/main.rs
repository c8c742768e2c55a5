fn main() {
    println!("certipose");
}
