//! vision-stub
