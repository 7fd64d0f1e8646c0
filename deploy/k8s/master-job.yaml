# The master: a Job that runs one experiment against every ready worker of
# the headless Service `tolman-worker` (its DNS name resolves to one address
# per ready pod) and writes the result files to the `tolman-results` claim.
# Change the `run` arguments for another preset, budget or seed; `kubectl
# logs job/tolman-master` follows the progress.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: tolman-results
  labels:
    app.kubernetes.io/part-of: tolman
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: tolman-master
  labels:
    app.kubernetes.io/name: tolman-master
    app.kubernetes.io/part-of: tolman
spec:
  backoffLimit: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: tolman-master
        app.kubernetes.io/part-of: tolman
    spec:
      restartPolicy: Never
      securityContext:
        runAsNonRoot: true
        runAsUser: 65532
        runAsGroup: 65532
        fsGroup: 65532
      containers:
        - name: master
          image: tolman-master:local
          imagePullPolicy: IfNotPresent
          args:
            - run
            - --preset
            - esn-fi-vickrey
            - --out
            - /results
            - --workers
            - tolman-worker:50051
            - --worker-wait
            - "300"
            - --token-file
            - /run/secrets/worker_token
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: worker-token
              mountPath: /run/secrets
              readOnly: true
            - name: results
              mountPath: /results
      volumes:
        - name: worker-token
          secret:
            secretName: tolman-worker-token
            defaultMode: 0440
            items:
              - key: token
                path: worker_token
        - name: results
          persistentVolumeClaim:
            claimName: tolman-results
