/* A unitree_hg peer built against the system's CycloneDDS C library (Debian: 0.10.2), with the types
 * compiled by that CycloneDDS's idlc from ddc/deploy/dds/unitree_hg.idl. It answers every rt/lowcmd
 * with one rt/lowstate that echoes the command field by field, so a test can check both directions:
 *   LowState_.tick                    = number of commands received so far
 *   LowState_.mode_pr / mode_machine  = the command's
 *   LowState_.motor_state[i].mode     = motor_cmd[i].mode
 *   q, dq, tau_est, ddq, vol          = motor_cmd[i].q, dq, tau, kp, kd
 *   motorstate, reserve[0]            = motor_cmd[i].reserve, i
 *   LowState_.reserve[0..3]           = LowCmd_.reserve[0..3]
 *   LowState_.version                 = { DDS_VERSION_MAJOR, DDS_VERSION_MINOR }
 *   LowState_.wireless_remote[j]      = j
 *   LowState_.crc                     = LowCmd_.crc
 * Usage: dds_echo_peer DOMAIN N  (config from CYCLONEDDS_URI; exits after N echoes or 30 s idle).
 *        dds_echo_peer typeinfo    (prints the XTypes type information and type map idlc generated, hex)
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "dds/dds.h"
#include "dds/version.h"
#include "unitree_hg.h"

static void dump(const char *name, const dds_topic_descriptor_t *d)
{
  printf("%s info ", name);
  for (uint32_t i = 0; i < d->type_information.sz; i++) printf("%02x", d->type_information.data[i]);
  printf("\n%s map ", name);
  for (uint32_t i = 0; i < d->type_mapping.sz; i++) printf("%02x", d->type_mapping.data[i]);
  printf("\n");
}

int main(int argc, char **argv)
{
  if (argc == 2 && strcmp(argv[1], "typeinfo") == 0) {
    dump("LowCmd_", &unitree_hg_msg_dds__LowCmd__desc);
    dump("LowState_", &unitree_hg_msg_dds__LowState__desc);
    return 0;
  }
  if (argc != 3) { fprintf(stderr, "usage: %s DOMAIN N\n", argv[0]); return 2; }
  dds_domainid_t domain = (dds_domainid_t) atoi(argv[1]);
  int n_max = atoi(argv[2]);
  dds_entity_t pp = dds_create_participant(domain, NULL, NULL);
  if (pp < 0) { fprintf(stderr, "participant: %s\n", dds_strretcode(-pp)); return 1; }
  dds_entity_t tcmd = dds_create_topic(pp, &unitree_hg_msg_dds__LowCmd__desc, "rt/lowcmd", NULL, NULL);
  dds_entity_t tst = dds_create_topic(pp, &unitree_hg_msg_dds__LowState__desc, "rt/lowstate", NULL, NULL);
  dds_qos_t *rq = dds_create_qos();
  dds_qset_reliability(rq, DDS_RELIABILITY_RELIABLE, DDS_SECS(1));
  dds_qset_history(rq, DDS_HISTORY_KEEP_ALL, 0);
  dds_entity_t rd = dds_create_reader(pp, tcmd, rq, NULL);
  dds_delete_qos(rq);
  dds_entity_t wr = dds_create_writer(pp, tst, NULL, NULL);
  if (tcmd < 0 || tst < 0 || rd < 0 || wr < 0) { fprintf(stderr, "entities failed\n"); return 1; }
  printf("peer cyclonedds %s domain %d ready\n", DDS_VERSION, (int) domain);
  fflush(stdout);

  dds_entity_t ws = dds_create_waitset(pp);
  dds_entity_t rc = dds_create_readcondition(rd, DDS_ANY_STATE);
  dds_waitset_attach(ws, rc, rd);
  int n = 0, idle = 0;
  static unitree_hg_msg_dds__LowCmd_ cmd;
  static unitree_hg_msg_dds__LowState_ st;
  while (n < n_max && idle < 30) {
    if (dds_waitset_wait(ws, NULL, 0, DDS_SECS(1)) <= 0) { idle++; continue; }
    idle = 0;
    void *samples[1] = { &cmd };
    dds_sample_info_t info[1];
    while (n < n_max && dds_take(rd, samples, info, 1, 1) > 0) {
      if (!info[0].valid_data) continue;
      n++;
      memset(&st, 0, sizeof st);
      st.version[0] = DDS_VERSION_MAJOR;
      st.version[1] = DDS_VERSION_MINOR;
      st.tick = (uint32_t) n;
      st.mode_pr = cmd.mode_pr;
      st.mode_machine = cmd.mode_machine;
      st.imu_state.quaternion[0] = 1.0f;
      for (int i = 0; i < 35; i++) {
        st.motor_state[i].mode = cmd.motor_cmd[i].mode;
        st.motor_state[i].q = cmd.motor_cmd[i].q;
        st.motor_state[i].dq = cmd.motor_cmd[i].dq;
        st.motor_state[i].tau_est = cmd.motor_cmd[i].tau;
        st.motor_state[i].ddq = cmd.motor_cmd[i].kp;
        st.motor_state[i].vol = cmd.motor_cmd[i].kd;
        st.motor_state[i].motorstate = cmd.motor_cmd[i].reserve;
        st.motor_state[i].reserve[0] = (uint32_t) i;
      }
      for (int j = 0; j < 40; j++) st.wireless_remote[j] = (uint8_t) j;
      for (int j = 0; j < 4; j++) st.reserve[j] = cmd.reserve[j];
      st.crc = cmd.crc;
      dds_write(wr, &st);
    }
  }
  printf("peer echoed %d\n", n);
  dds_sleepfor(DDS_MSECS(200)); /* let the last sample go out */
  dds_delete(pp);
  return n == n_max ? 0 : 1;
}
