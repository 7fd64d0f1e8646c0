# The shared worker token, mounted by the workers and the master at
# /run/secrets/worker_token. Do not apply this file as it is: make a random
# token and create the Secret from it instead, e.g.
#
#   head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n' > worker-token
#   kubectl create secret generic tolman-worker-token --from-file=token=worker-token
#
# The placeholder below is public: a cluster using it is open to anyone who
# can reach the workers.
apiVersion: v1
kind: Secret
metadata:
  name: tolman-worker-token
  labels:
    app.kubernetes.io/part-of: tolman
type: Opaque
stringData:
  token: REPLACE-WITH-A-RANDOM-TOKEN
