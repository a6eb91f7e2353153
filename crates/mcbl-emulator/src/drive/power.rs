//! What a supply sag does to a drive: it keeps what its EEPROM holds (node number, baud rate,
//! identity) and loses everything else.

use super::Drive;

impl Drive {
    /// The supply is gone: the output stage is off, so the shaft stops where it stands.
    pub fn lose_power(&mut self) {
        self.enabled = false;
    }

    /// The supply is back: the state of a drive just switched on. Its position counter starts
    /// at 0 wherever the shaft stands, so a host that knew the shaft's place no longer can
    /// read it from `POS`. The shaft's physical condition (temperature, a blocked shaft) is
    /// not the electronics' and stays.
    pub fn power_up(&mut self) {
        let mut fresh = Drive::new(self.node, self.power_on_answer_mode, 0.0);
        fresh.identity = std::mem::take(&mut self.identity);
        fresh.baud = self.baud;
        fresh.temperature_c = self.temperature_c;
        fresh.overtemperature = self.overtemperature;
        fresh.deviation_error = self.deviation_error;
        std::mem::swap(&mut fresh.shaft, &mut self.shaft);
        fresh.shaft.shift(-self.position);
        *self = fresh;
    }
}
