/* PacketHardware + UdpEndpoint in C: to be written (stub so that the library links). */
#include "hzd_tick.h"

#include <math.h>
#include <string.h>

int hzd_decode_state(const hzd_protocol *protocol, const uint8_t *data, size_t size, double stamp, hzd_state *out) {
    (void)protocol; (void)data; (void)size; (void)stamp; (void)out;
    return HZD_MALFORMED;
}
int hzd_encode_command(const hzd_protocol *protocol, uint8_t *out, uint32_t sequence, uint64_t timestamp_us,
                       int enable, uint32_t state_sequence, const double *setpoints) {
    (void)out; (void)sequence; (void)timestamp_us; (void)enable; (void)state_sequence; (void)setpoints;
    return protocol->command_size;
}
void hzd_driver_init(hzd_driver *driver, const hzd_protocol *protocol) {
    memset(driver, 0, sizeof *driver);
    driver->protocol = *protocol;
    driver->fd = -1;
    driver->clock_override = NAN;
}
void hzd_driver_configure(hzd_driver *driver, int fd, uint32_t peer_address, uint16_t peer_port) {
    driver->fd = fd; driver->peer_address = peer_address; driver->peer_port = peer_port;
}
void hzd_driver_activate(hzd_driver *driver) { driver->active = 1; }
void hzd_driver_deactivate(hzd_driver *driver) { driver->active = 0; }
double hzd_driver_now(const hzd_driver *driver) { return driver->clock_override; }
int hzd_driver_read(hzd_driver *driver) { (void)driver; return 0; }
int hzd_driver_state_is_stale(const hzd_driver *driver, double now) { (void)driver; (void)now; return 1; }
int hzd_driver_write(hzd_driver *driver, const double *torque) { (void)driver; (void)torque; return HZD_OK; }
