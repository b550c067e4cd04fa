//! Who the emulated SubDevice says it is (SII and CoE 0x1018), shared with the MainDevice
//! backend. The vendor id is not an ETG-assigned one.

pub const VENDOR_ID: u32 = 0x0000_0E7C;
pub const PRODUCT_CODE: u32 = 0x0000_0001;
pub const REVISION: u32 = 0x0001_0000;
pub const SERIAL: u32 = 1;
pub const NAME: &str = "hil-flexjoint";
pub const DESCRIPTION: &str = "hil-flexjoint CiA 402 drive emulator";
/// CiA 402 servo drive (0x1000).
pub const DEVICE_TYPE: u32 = 0x0002_0192;
