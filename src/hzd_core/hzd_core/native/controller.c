/* HzdController in C: to be written (stub so that the library links). */
#include "hzd_tick.h"

#include <string.h>

void hzd_controller_init(hzd_controller *controller, const hzd_config *config, const hzd_gait *gait) {
    memset(controller, 0, sizeof *controller);
    controller->config = *config;
    controller->gaits[0] = *gait;
    controller->pending = -1;
}
void hzd_controller_set_config(hzd_controller *controller, const hzd_config *config) { controller->config = *config; }
void hzd_controller_request_gait(hzd_controller *controller, const hzd_gait *gait) { (void)controller; (void)gait; }
void hzd_controller_reset(hzd_controller *controller) { controller->reset_requested = 1; }
void hzd_controller_fault(hzd_controller *controller, const char *reason) {
    controller->fault_requested = 1;
    strncpy(controller->fault_reason, reason, HZD_REASON_SIZE - 1);
}
void hzd_controller_update(hzd_controller *controller, const hzd_state *state, double now, double *torque,
                           hzd_info *info) {
    (void)controller; (void)state; (void)now; (void)torque; (void)info;
}
