# Workers: a Deployment of stateless gRPC workers behind a headless Service,
# so that the Service's DNS name resolves to one address per ready pod (the
# master re-resolves it, so scaling the Deployment up or down mid-run is
# fine). Images come from deploy/build-images.sh; load them into the
# cluster's nodes (`kind load docker-image tolman-worker:local`, or push them
# to your registry and change `image:`).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: tolman-worker
  labels:
    app.kubernetes.io/name: tolman-worker
    app.kubernetes.io/part-of: tolman
spec:
  replicas: 4
  selector:
    matchLabels:
      app.kubernetes.io/name: tolman-worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: tolman-worker
        app.kubernetes.io/part-of: tolman
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 65532
        runAsGroup: 65532
        fsGroup: 65532
      containers:
        - name: worker
          image: tolman-worker:local
          imagePullPolicy: IfNotPresent
          args:
            - --listen
            - 0.0.0.0:50051
            - --token-file
            - /run/secrets/worker_token
            - --threads
            - "2"
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
          # The kubelet's own gRPC health client (grpc.health.v1, service "").
          readinessProbe:
            grpc:
              port: 50051
            initialDelaySeconds: 2
            periodSeconds: 5
            timeoutSeconds: 3
          livenessProbe:
            grpc:
              port: 50051
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          resources:
            requests:
              cpu: "2"
              memory: 256Mi
            limits:
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: worker-token
              mountPath: /run/secrets
              readOnly: true
      volumes:
        - name: worker-token
          secret:
            secretName: tolman-worker-token
            defaultMode: 0440
            items:
              - key: token
                path: worker_token
---
apiVersion: v1
kind: Service
metadata:
  name: tolman-worker
  labels:
    app.kubernetes.io/name: tolman-worker
    app.kubernetes.io/part-of: tolman
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: tolman-worker
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
